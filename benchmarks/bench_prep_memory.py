"""Peak RSS and seconds per frame of preprocessing (and KISS-ICP) against sequence length.

    python benchmarks/bench_prep_memory.py [--frames 100 400] [--before REV] [--kiss-icp]

For each length N, writes a real-sized KITTI-like sequence (1241x376, 121,600-point HDL-64E
scans: the suite's `write_bench_sequence`) and runs, each in a fresh subprocess so that
``ru_maxrss`` is its own: ``build_sequence_cache`` of this tree; optionally the same of
``cache.py`` at git revision ``--before`` (which wrote through memory maps); optionally
``kiss_icp_trajectory_cached``. Prints one JSON object: peak RSS (MiB) and s/frame per run.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from egofusion.bench.data import write_bench_sequence
from egofusion.testing.kitti_fixture import KITTI_SIZE

BEFORE_REV = "2880bdd"

_PREP = """
import resource, sys, time
if sys.argv[3] != "-":
    import importlib.util, subprocess, tempfile, pathlib
    src = subprocess.run(["git", "show", sys.argv[3] + ":src/egofusion/data/cache.py"],
                         cwd=sys.argv[4], check=True, capture_output=True, text=True).stdout
    p = pathlib.Path(tempfile.mkdtemp()) / "old_cache.py"
    p.write_text(src)
    spec = importlib.util.spec_from_file_location("old_cache", p)
    cache = importlib.util.module_from_spec(spec)
    sys.modules["old_cache"] = cache  # dataclasses look their module up
    spec.loader.exec_module(cache)
else:
    from egofusion.data import cache
t0 = time.perf_counter()
entry = cache.build_sequence_cache(sys.argv[1], "00", sys.argv[2], progress=False)
dt = time.perf_counter() - t0
print(dt / entry.n_frames, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""

_KISS = """
import resource, sys, time
from egofusion.data.kitti import open_sequence
from egofusion.evaluation.baselines import kiss_icp_trajectory_cached
seq = open_sequence(sys.argv[1], "00")
t0 = time.perf_counter()
T = kiss_icp_trajectory_cached(seq, sys.argv[2])
print((time.perf_counter() - t0) / len(T), resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def _run(code: str, *args: str) -> dict[str, float]:
    proc = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True)
    if proc.returncode:
        raise RuntimeError(f"benchmark subprocess failed:\n{proc.stderr[-3000:]}")
    out = proc.stdout
    s_per_frame, maxrss_kib = out.split()[-2:]
    return {"s_per_frame": round(float(s_per_frame), 4), "peak_rss_mib": int(maxrss_kib) / 1024}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, nargs="+", default=[100, 400])
    ap.add_argument("--before", default=None, help=f"also run cache.py at this rev ({BEFORE_REV})")
    ap.add_argument("--kiss-icp", action="store_true")
    ap.add_argument("--no-prep", action="store_true", help="skip preprocessing (KISS-ICP only)")
    ap.add_argument("--work", type=Path, default=None)
    args = ap.parse_args(argv)
    repo = str(Path(__file__).resolve().parents[1])
    work = args.work or Path(tempfile.mkdtemp(prefix="bench_mem_"))
    out: dict = {"image_wh": list(KITTI_SIZE)}
    for n in args.frames:
        root = work / f"kitti{n}"
        write_bench_sequence(root, n_frames=n)
        row = out[str(n)] = {}
        if not args.no_prep:
            row["after"] = _run(_PREP, str(root), str(work / f"cache{n}"), "-", repo)
            print(n, "after", row["after"], flush=True)
        if args.before:
            row["before"] = _run(_PREP, str(root), str(work / f"old{n}"), args.before, repo)
            print(n, "before", row["before"], flush=True)
        if args.kiss_icp:
            row["kiss_icp"] = _run(_KISS, str(root), str(work / f"kiss{n}"))
            print(n, "kiss_icp", row["kiss_icp"], flush=True)
        shutil.rmtree(root)
        for p in work.glob(f"*{n}"):
            shutil.rmtree(p, ignore_errors=True)
    print(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
