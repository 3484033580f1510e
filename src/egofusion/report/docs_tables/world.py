"""docs/PERFORMANCE.md's world-generation figures: where a frame's time goes and what the
preset's costliest fields would save, from the newest ``docs/results/bench/world_*.json``
(``python benchmarks/bench_world.py``)."""

from __future__ import annotations

from pathlib import Path

from egofusion.report.docs_tables.augment import _load
from egofusion.report.docs_tables.formatting import _md_table, _num
from egofusion.report.docs_tables.results import BENCH, newest_bench_file


def world_generation(root: Path, page: Path) -> str:
    """The per-frame stages, the renderer's steps and the variants' render ratios."""
    f = newest_bench_file(root, "world")
    if f is None:
        return f"*No `{BENCH.as_posix()}/world_*.json` yet (`python benchmarks/bench_world.py`).*"
    d = f.data
    w, h = d["image_size"]
    rows = [
        [f"`{k}`", f"{_num(v['median'])} [{_num(v['min'])} .. {_num(v['max'])}]"]
        for k, v in d["stage_ms"].items()
    ]
    lines = _md_table(["stage (a frame)", "ms, median [min .. max]"], rows, "lr")
    steps = ", ".join(f"{v['what']} {100 * v['share']:.0f} %" for v in d["render_steps"].values())
    lines += [
        "",
        f"Inside the renders (cProfile, cumulative shares of the render time; steps nest): "
        f"{steps}.",
        "",
    ]
    rows = [
        [
            f"`{name}`",
            f"{_num(v['camera_ms'])} / {_num(v['lidar_ms'])}",
            f"x{v['render_over_preset']:.2f} [{v['render_over_preset_min']:.2f} .. "
            f"{v['render_over_preset_max']:.2f}]",
        ]
        for name, v in d["variants"].items()
    ]
    base = d["preset_render_ms"]
    rows.insert(0, ["the preset", f"{_num(base['camera'])} / {_num(base['lidar'])}", "x1"])
    lines += _md_table(
        ["preset field changed", "camera / LiDAR ms a frame", "render time, paired per frame"],
        rows,
        "lrr",
    )
    command = f.provenance.get("command") or "python benchmarks/bench_world.py"
    lines += [
        "",
        f"*`{command}`: sequence {d['sequence']} of the `{d['preset']}` preset ({w}x{h}), "
        f"{d['frames']} frames, one thread, the variants interleaved frame by frame with the "
        f"preset. From {f.source(page)} on {f.cpu}; {_load(d.get('host') or {})}.*",
    ]
    return "\n".join(lines)
