"""``egofusion-kitti-imu``: the IMU files of real KITTI odometry sequences, from the raw drives.

    egofusion-kitti-imu --raw RAW --odometry ODOMETRY [--sequences 00-10] [--min-samples 3]

Writes ``ODOMETRY/sequences/NN/oxts/{data.txt, timestamps.txt, calib_imu_to_velo.txt}`` for each
sequence (default 00-10; 03 has no raw IMU and is skipped with a warning) from the drives under
``RAW`` (:mod:`egofusion.data.kitti_oxts`), and prints one summary line a sequence. A sequence
that fails (a drive not downloaded, a malformed file) prints its error and the others go on;
the exit status is then 2. Reruns overwrite the files.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence

from egofusion.data.kitti import KittiFormatError, list_sequences, parse_sequences, sequence_dir
from egofusion.data.kitti_oxts import (
    CLOCK_TOLERANCE_S,
    ODOMETRY_TO_RAW,
    build_sequence_imu,
    imu_sequences,
)


def parse_sequence_spec(spec: str) -> list[str]:
    """``"00-10"``, ``"00,04,09"``, ``"4"`` -> sorted two-digit ids; ValueError otherwise."""
    out = parse_sequences(spec) or []
    if not out:
        raise ValueError(f"bad sequence spec {spec!r}: no sequence; use e.g. 00-10")
    return out


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="egofusion-kitti-imu", description=__doc__.splitlines()[0])
    ap.add_argument("--raw", required=True, help="KITTI raw root (holds 2011_09_30/, 2011_10_03/)")
    ap.add_argument(
        "--odometry", required=True, help="KITTI odometry root (holds sequences/NN/times.txt)"
    )
    ap.add_argument(
        "--sequences",
        default=f"{min(ODOMETRY_TO_RAW)}-{max(ODOMETRY_TO_RAW)}",
        help="e.g. 00-10 or 00,04,09 (default: %(default)s; 03 is skipped)",
    )
    ap.add_argument(
        "--min-samples",
        type=int,
        default=3,
        help="a frame pair with fewer IMU samples is reported short (default: %(default)s)",
    )
    ap.add_argument(
        "--clock-tolerance",
        type=float,
        default=CLOCK_TOLERANCE_S,
        help="seconds the synced camera times may differ from times.txt before a warning "
        "(default: %(default)s)",
    )
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    ap = _parser()
    args = ap.parse_args(argv)
    try:
        ids = imu_sequences(parse_sequence_spec(args.sequences))
        present = set(list_sequences(args.odometry))
    except (ValueError, KittiFormatError) as e:
        ap.error(str(e))
    t0 = time.perf_counter()
    failed = []
    for s in ids:
        if s not in present:
            print(f"{s}  FAILED: {sequence_dir(args.odometry, s)}: folder not found", flush=True)
            failed.append(s)
            continue
        try:
            summary = build_sequence_imu(
                args.raw, args.odometry, s, min_samples=args.min_samples,
                clock_tolerance=args.clock_tolerance,
            )  # fmt: skip
        except KittiFormatError as e:
            print(f"{s}  FAILED: {e}", flush=True)
            failed.append(s)
            continue
        print(summary.line(), flush=True)
    done = len(ids) - len(failed)
    tail = f"; failed: {', '.join(failed)}" if failed else ""
    print(f"built {done} of {len(ids)} sequence(s) in {time.perf_counter() - t0:.1f} s{tail}")
    return 2 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
