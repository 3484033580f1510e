"""Where the synthetic world's generation time goes: per frame, by stage and inside the renderer.

    OMP_NUM_THREADS=1 python benchmarks/bench_world.py [--sequence 00] [--frames 30]
        [--preset default] [--out world.json]

Builds one sequence of the preset (``data/synth/world.build_sequence``: trajectory, scene,
Embree scenes) and times, per frame, what ``generate_world`` does for it
(``_write_sequence``): the camera render, the LiDAR render, the PNG write and the scan write,
into a temporary folder; then profiles the same frames' camera and LiDAR renders (cProfile)
and reports the cumulative seconds of the renderer's steps (ray casts, shadow rays, materials
and textures, normals, the camera's response and motion blur, the LiDAR's noise model), so a
plan to make the world faster starts from measured shares.

``--variants`` times the renders again with one preset field changed each (default:
``supersample=1``, ``lidar_azimuth=360``, both, ``shadows=false``): what each would save, and what it
would change (each changes the world's bytes, so its version and every published result).

The figures: build seconds; each stage's median ms a frame with its range; each renderer
step's share of the render time; and ``world_s_estimate``: the default world's frame count
(``SynthPreset.n_frames`` over its sequences, 03 without LiDAR) times the per-frame total,
divided by the processes ``generate_world`` uses here (``world.default_workers``), recorded as
``world_processes``. Writes
``docs/results/bench/world_<cpu>_<date>.json`` (atomically; ``--out`` elsewhere) with the host
block and a provenance block.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BENCH = REPO / "docs" / "results" / "bench"
# The renderer's steps whose cumulative time the profile reports (function names of render.py).
STEPS = {
    "cast": "first-hit ray casts (Embree), static scene and cars",
    "occluded": "shadow rays (Embree occlusion)",
    "_material": "materials and procedural textures",
    "_normals": "shading normals",
    "_camera_response": "camera response (exposure, noise, vignetting)",
    "_motion_blur": "motion blur",
    "_render_lidar_noisy": "the LiDAR's noise model (beam divergence, dropouts, range noise)",
}


def main(argv: list[str] | None = None) -> int:
    import cv2
    import numpy as np
    import torch

    from egofusion.bench.report import publish
    from egofusion.bench.stats import paired_ratios, spread
    from egofusion.bench.suite import host_info
    from egofusion.data.kitti_writers import write_image, write_velodyne
    from egofusion.data.synth.presets import get_preset
    from egofusion.data.synth.world import build_sequence, default_workers

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sequence", default="00")
    p.add_argument("--frames", type=int, default=30)
    p.add_argument("--preset", default="default")
    p.add_argument("--out", type=Path, help="the JSON (default docs/results/bench/world_...)")
    p.add_argument(
        "--variants",
        default="supersample=1,lidar_azimuth=360,supersample=1+lidar_azimuth=360,shadows=false",
        help="preset fields changed, comma-separated; a+b changes both at once ('' for none)",
    )
    a = p.parse_args(argv)
    started = time.time()
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    host = host_info()

    t0 = time.perf_counter()
    world = build_sequence(a.sequence, a.preset)
    build_s = time.perf_counter() - t0
    frames = min(a.frames, len(world.trajectory.times))
    r = world.renderer
    stages: dict[str, list[float]] = {k: [] for k in ("camera", "lidar", "png", "scan")}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(frames):
            t = [time.perf_counter()]
            image, _ = r.render_camera(i)
            t.append(time.perf_counter())
            scan, _ = r.render_lidar(i) if world.has_velodyne else (np.zeros((0, 4)), None)
            t.append(time.perf_counter())
            write_image(Path(tmp) / f"{i:06d}.png", image)
            t.append(time.perf_counter())
            if world.has_velodyne:
                write_velodyne(Path(tmp) / f"{i:06d}.bin", scan)
            t.append(time.perf_counter())
            for key, a0, a1 in zip(stages, t, t[1:], strict=False):
                stages[key].append(1e3 * (a1 - a0))
            print(f"frame {i + 1}/{frames}", file=sys.stderr)

    prof = cProfile.Profile()
    prof.enable()
    for i in range(frames):
        r.render_camera(i)
        if world.has_velodyne:
            r.render_lidar(i)
    prof.disable()
    stats = pstats.Stats(prof)
    profiled = stats.total_tt
    cumulative: dict[str, float] = {}
    for (filename, _, name), (_, _, _, ct, _) in stats.stats.items():
        if filename.endswith("render.py") and name in STEPS:
            cumulative[name] = cumulative.get(name, 0.0) + ct

    # The variants, interleaved frame by frame with the preset itself (load falls on all alike).
    worlds = {"preset": world}
    for item in filter(None, a.variants.split(",")):
        fields = {}
        for pair in item.split("+"):  # supersample=1+lidar_azimuth=360: both at once
            key, value = pair.split("=")
            field = getattr(get_preset(a.preset), key)
            fields[key] = value.lower() == "true" if isinstance(field, bool) else type(field)(value)
        worlds[item] = build_sequence(a.sequence, replace(get_preset(a.preset), **fields))
    renders: dict[str, dict[str, list[float]]] = {k: {"camera": [], "lidar": []} for k in worlds}
    for w in worlds.values():  # warm-up: first-frame allocations and caches
        w.renderer.render_camera(0)
    for i in range(frames):
        for name in list(worlds)[:: 1 if i % 2 == 0 else -1]:
            w = worlds[name]
            t0 = time.perf_counter()
            w.renderer.render_camera(i)
            t1 = time.perf_counter()
            if w.has_velodyne:
                w.renderer.render_lidar(i)
            renders[name]["camera"].append(1e3 * (t1 - t0))
            renders[name]["lidar"].append(1e3 * (time.perf_counter() - t1))
    base = [c + li for c, li in zip(*renders["preset"].values(), strict=True)]
    variants = {}
    for name, ms in list(renders.items())[1:]:
        total = [c + li for c, li in zip(ms["camera"], ms["lidar"], strict=True)]
        variants[name] = {
            "camera_ms": statistics.median(ms["camera"]),
            "lidar_ms": statistics.median(ms["lidar"]),
            **spread("render_over_preset", paired_ratios(total, base)),
        }
    preset_render = {k: statistics.median(v) for k, v in renders["preset"].items()}

    per_frame = {k: statistics.median(v) for k, v in stages.items()}
    preset = get_preset(a.preset)
    n = {s: preset.n_frames(s) for s in preset.sequences}
    no_lidar = n.get("03", 0)
    frame_ms = per_frame["camera"] + per_frame["png"]
    scan_ms = per_frame["lidar"] + per_frame["scan"]
    processes = default_workers()  # what generate_world uses here
    estimate = (
        (sum(n.values()) * frame_ms + (sum(n.values()) - no_lidar) * scan_ms) / 1e3 / processes
    )
    result = {
        "benchmark": "bench_world",
        "preset": a.preset,
        "sequence": world.seq_id,
        "frames": frames,
        "image_size": list(world.image_size),
        "build_s": round(build_s, 2),
        "stage_ms": {
            k: {"median": statistics.median(v), "min": min(v), "max": max(v)}
            for k, v in stages.items()
        },
        "render_profile_s": round(profiled, 2),
        "render_steps": {
            name: {"seconds": round(s, 3), "share": s / profiled, "what": STEPS[name]}
            for name, s in sorted(cumulative.items(), key=lambda kv: -kv[1])
        },
        "preset_render_ms": preset_render,
        "variants": variants,
        "world_frames": sum(n.values()),
        "world_s_estimate": round(estimate, 1),
        "world_processes": processes,
        "host": host,
    }
    print(f"CPU: {host['cpu_model']}, 1 thread; sequence {world.seq_id}, {frames} frames")
    print(f"build (trajectory, scene, Embree): {build_s:.2f} s")
    for k, v in result["stage_ms"].items():
        print(f"{k:8s} {v['median']:8.1f} ms a frame [{v['min']:.1f} .. {v['max']:.1f}]")
    print(f"renderer steps (cumulative, of {profiled:.1f} s profiled; steps nest):")
    for name, v in result["render_steps"].items():
        print(f"  {name:22s} {v['seconds']:7.2f} s  {100 * v['share']:5.1f} %  {v['what']}")
    print(
        f"{'preset':22s} camera {preset_render['camera']:.1f} ms, "
        f"lidar {preset_render['lidar']:.1f} ms (interleaved with the variants)"
    )
    for item, v in variants.items():
        print(
            f"{item:22s} camera {v['camera_ms']:.1f} ms, lidar {v['lidar_ms']:.1f} ms: the "
            f"render x{v['render_over_preset']:.2f} [{v['render_over_preset_min']:.2f} .. "
            f"{v['render_over_preset_max']:.2f}] of the preset's"
        )
    print(
        f"the {preset.name} world ({result['world_frames']} frames) at this rate on "
        f"{processes} processes: "
        f"about {estimate:.0f} s"
    )
    publish(result, "world", BENCH, out=a.out, started=started)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
