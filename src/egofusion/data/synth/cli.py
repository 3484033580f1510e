"""``egofusion-synth``: generate a synthetic KITTI world from the command line.

Example: ``egofusion-synth --preset default --out data/synthetic --seed 0 --sequences 00-10``;
``--sensor-noise none`` writes today's perfect sensors (exact geometry), the default ``kitti``
the HDL-64E and camera models of sensors.py; ``--randomize`` writes the randomized world, each
sequence in its own drawn look (randomize.py: textures, colours, sun, sky, haze, exposure).
"""

from __future__ import annotations

import argparse
import sys
import time

from egofusion.data.synth.presets import PRESETS
from egofusion.data.synth.sensors import DEFAULT_SENSOR_NOISE, SENSOR_NOISE
from egofusion.data.synth.world import generate_world, parse_sequences


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="egofusion-synth", description=__doc__.splitlines()[0])
    ap.add_argument("--preset", choices=sorted(PRESETS), default="default")
    ap.add_argument("--out", required=True, help="output folder (KITTI odometry layout)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--sequences", default=None, help="e.g. 00-10 or 00,04,09 (default: the preset's)"
    )
    ap.add_argument(
        "--workers",
        type=int,
        default=None,
        help="processes (default: one per usable core for worlds over 200 frames)",
    )
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument(
        "--sensor-noise",
        choices=list(SENSOR_NOISE),
        default=DEFAULT_SENSOR_NOISE,
        help="sensor models (default: %(default)s; 'none' = perfect sensors)",
    )
    ap.add_argument(
        "--randomize",
        action="store_true",
        help="domain randomisation: a drawn look per sequence (randomize.py; same geometry)",
    )
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    try:
        seqs = parse_sequences(args.sequences)
        out = generate_world(
            args.out, args.preset, args.seed, seqs, progress=not args.no_progress,
            workers=args.workers, sensor_noise=args.sensor_noise, randomize=args.randomize,
        )  # fmt: skip
    except (ValueError, KeyError) as e:
        ap.error(str(e).strip("'\""))
    print(f"wrote {out} in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
