"""How far the synthetic IMU drifts when dead-reckoned from its files: docs/DATA.md's figures.

Writes ``docs/results/imu_drift/drift.json`` (atomically, with a provenance block), from which
``python -m egofusion.report.docs_tables --write`` renders docs/DATA.md's dead-reckoning block:

1. ``sequences``: the worst position, attitude and heading errors up to 10 s, 60 s and the whole
   span (``egofusion.data.synth.imu_drift.drift_figures``) of the default preset's 00 and 10
   and the full-length 00, for the perfect IMU and for KITTI-level noise under each seed.
2. ``gyro_heading_drift``: the heading drift of each gyro noise term after 30 s on the default
   preset's 10, RMS over 12 seeds, against what its figure predicts; ``accel_position_drift``
   the same for the accelerometer's white noise in position.

The numbers are deterministic (every noise stream is seeded); the run takes about 20 s on one
core, most of it the full-length 00 (4541 frames, 45k IMU records written four times).

    OMP_NUM_THREADS=1 python benchmarks/imu_drift.py
    python benchmarks/imu_drift.py --out /tmp/drift.json --seeds 0,1,2
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from egofusion.atomic import atomic_write_text
from egofusion.data.synth import PRESETS
from egofusion.data.synth.imu import imu_truth
from egofusion.data.synth.imu_drift import (
    TERMS,
    accel_position_drift,
    drift_figures,
    gyro_heading_drift,
)
from egofusion.data.synth.rig import T_CAM0_VELO
from egofusion.data.synth.trajectory import generate_trajectory
from egofusion.provenance import provenance

OUT = Path(__file__).resolve().parents[1] / "docs" / "results" / "imu_drift" / "drift.json"
#: (preset, sequence), in the table's order.
SEQUENCES = (("default", "00"), ("default", "10"), ("full", "00"))
#: The term-by-term checks: sequence, seconds, seeds (tests/test_synth_imu.py's).
TERM_PRESET, TERM_SEQ, TERM_SPAN_S, TERM_SEEDS = "default", "10", 30.0, 12


def _ratio(measured: float, predicted: float, unit: str, scale: float = 1.0) -> dict:
    return {
        f"measured_{unit}": measured * scale,
        f"predicted_{unit}": predicted * scale,
        "ratio": measured / predicted,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=OUT, help=f"default: {OUT.name} in docs/results")
    ap.add_argument("--seeds", default="0,1,2", help="noise seeds of the noisy rows")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    started = time.time()

    sequences = []
    for preset, seq in SEQUENCES:
        n = PRESETS[preset].n_frames(seq)
        t0 = time.perf_counter()
        with tempfile.TemporaryDirectory(prefix="imu_drift_") as tmp:
            rows = drift_figures(seq, n, Path(tmp), seeds)
        sequences.append({"preset": preset, "sequence": seq, "frames": n, "imu": rows})
        print(f"{preset} {seq} ({n} frames): {time.perf_counter() - t0:.0f} s")
        for r in rows:
            w = " ".join(
                f"{k}: {r[k]['position_m']:.3g} m {r[k]['attitude_deg']:.2g} deg "
                f"heading {r[k]['heading_deg']:.2g} deg"
                for k in ("10s", "60s", "all")
            )
            print(f"  {r['imu']:<8} {w}")

    n = PRESETS[TERM_PRESET].n_frames(TERM_SEQ)
    truth = imu_truth(generate_trajectory(TERM_SEQ, n, 0), T_CAM0_VELO)
    seeds_t = range(TERM_SEEDS)
    terms = {
        term: _ratio(
            *gyro_heading_drift(truth, term, TERM_SEQ, TERM_SPAN_S, seeds_t),
            "deg",
            float(np.rad2deg(1.0)),
        )
        for term in TERMS
    }
    accel = _ratio(*accel_position_drift(truth, TERM_SEQ, TERM_SPAN_S, seeds_t), "m")
    where = {"preset": TERM_PRESET, "sequence": TERM_SEQ, "span_s": TERM_SPAN_S}
    result = {
        "benchmark": "imu_drift",
        "what": "dead reckoning of the synthetic IMU read back from its files, worst errors "
        "against the poses (egofusion.data.synth.imu_drift)",
        "noise": "perfect IMU (--sensor-noise none) and ImuNoise() (--sensor-noise kitti)",
        "seeds": seeds,
        "sequences": sequences,
        "gyro_heading_drift": {**where, "seeds": TERM_SEEDS, "terms": terms},
        "accel_position_drift": {**where, "seeds": TERM_SEEDS, **accel},
        "provenance": provenance(started=started),
    }
    for term, r in terms.items():
        print(f"gyro {term}: heading drift over prediction {r['ratio']:.3f}")
    print(f"accelerometer white noise: position drift over prediction {accel['ratio']:.3f}")
    atomic_write_text(args.out, json.dumps(result, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
