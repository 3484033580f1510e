"""A new user's first ``python train.py``: a fresh clone, an empty cache, the defaults.

Clones this checkout's HEAD (or ``--commit``) into a temporary folder, runs ``python train.py``
there with the clone's ``src/`` first on ``PYTHONPATH`` (what ``pip install -e .`` in the clone
gives, without re-pointing this environment's install) and the clone's own empty
``.egofusion_cache/``, so the run generates the synthetic world, preprocesses it, trains 16
epochs and tests, as the README's first command does. Threads are the machine's default (all
cores), and the machine should be otherwise idle: the host block records the 1-minute load at
the start and the end.

The stages come from the run's ``train.log`` timestamps and ``provenance.json``:

- ``world_generation``: from the trainer's setup line to the first cache build, less that
  build's own seconds;
- ``preprocessing``: the cache builds' seconds, summed (flow, depth, crop per sequence);
- ``training_16_epochs``: from the last cache build to ``Trainer.fit`` stopping;
- ``test_and_baselines``: from there to the run's end.

Writes ``docs/results/bench/main_job_<cpu>_<date>.json`` (atomically; ``--out`` elsewhere),
which README's fresh-clone line is generated from (``python -m egofusion.report.docs_tables
--write``).

    python benchmarks/bench_main_job.py                  # about 10 minutes on 2 cores
    python benchmarks/bench_main_job.py --keep /tmp/clone --out main_job.json
    python benchmarks/bench_main_job.py --out /tmp/tiny.json +debug=tiny   # the script itself
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

from egofusion.bench.report import write_json
from egofusion.bench.suite import host_info
from egofusion.hardware import cpu_slug

REPO = Path(__file__).resolve().parents[1]
BENCH = REPO / "docs" / "results" / "bench"
STAMP = re.compile(r"^\[(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d{3})\]")
BUILT = re.compile(r"sequence \S+: built .* in ([0-9.]+) s")


def _stamp(line: str) -> float | None:
    m = STAMP.match(line)
    return datetime.strptime(m.group(1), "%Y-%m-%d %H:%M:%S,%f").timestamp() if m else None


def stages(train_log: Path, end: float) -> dict[str, float]:
    """The four stages' seconds from a fresh run's ``train.log`` and its end time."""
    setup = built_first = built_last = fit_end = None
    build_s: list[float] = []
    for line in train_log.read_text(encoding="utf-8").splitlines():
        t = _stamp(line)
        if t is None:
            continue
        if setup is None and "GPU available" in line:
            setup = t
        m = BUILT.search(line)
        if m:
            build_s.append(float(m.group(1)))
            built_first = t if built_first is None else built_first
            built_last = t
        if "`Trainer.fit` stopped" in line:
            fit_end = t
    missing = [
        name
        for name, v in (("setup", setup), ("cache build", built_first), ("fit end", fit_end))
        if v is None
    ]
    if missing:
        raise SystemExit(
            f"bench_main_job: {train_log} has no {', '.join(missing)} line: not a fresh run "
            "(a cache that already existed builds nothing)"
        )
    return {
        "world_generation": round(built_first - build_s[0] - setup, 1),
        "preprocessing": round(sum(build_s), 1),
        "training_16_epochs": round(fit_end - built_last, 1),  # the CPU preset's epochs
        "test_and_baselines": round(end - fit_end, 1),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--commit", default="HEAD", help="what to clone (default HEAD)")
    p.add_argument("--out", type=Path, default=None, help="the JSON (default docs/results/bench)")
    p.add_argument("--keep", type=Path, default=None, help="clone here and keep it")
    p.add_argument(
        "overrides", nargs="*", help="added to train.py (e.g. +debug=tiny to check this script)"
    )
    args = p.parse_args(argv)

    host_start = host_info()
    work = Path(tempfile.mkdtemp(prefix="egofusion-main-job-")) if args.keep is None else args.keep
    clone = work / "egofusion" if args.keep is None else args.keep
    subprocess.run(["git", "clone", "-q", "--no-hardlinks", str(REPO), str(clone)], check=True)
    subprocess.run(["git", "-C", str(clone), "checkout", "-q", args.commit], check=True)
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    env["PYTHONPATH"] = os.pathsep.join([str(clone / "src"), env.get("PYTHONPATH", "")])
    print(f"bench_main_job: python train.py in {clone}", flush=True)
    t0 = time.time()
    cmd = [sys.executable, "train.py", *args.overrides]
    subprocess.run(cmd, cwd=clone, env=env, check=True)
    wall = time.time() - t0
    run = Path((clone / "outputs" / "latest.txt").read_text().strip())
    run = run if run.is_absolute() else clone / run
    prov = json.loads((run / "provenance.json").read_text())
    end = datetime.strptime(prov["end"], "%Y-%m-%dT%H:%M:%S%z").timestamp()
    metrics = json.loads((run / "metrics.json").read_text())
    summary = json.loads((run / "summary.json").read_text())
    host = host_info()
    machine = prov.get("machine") or {}
    out = {
        "what": "fresh clone, `python train.py` (defaults, seed 42), the default threads, "
        "the machine otherwise idle (load in host_start and host_end)",
        "command": f"python benchmarks/bench_main_job.py {' '.join(args.overrides)}".strip()
        + f" (git clone; python train.py at {prov.get('commit', '?')[:7]})",
        "wall_s_total": round(wall),
        "stages_s": stages(run / "train.log", end),
        "test_mean": {method: seqs["mean"] for method, seqs in metrics.items()},
        "summary": summary,
        "provenance": prov,
        "host_start": host_start,
        "host_end": host,
    }
    path = args.out or BENCH / f"main_job_{cpu_slug(machine)}_{time.strftime('%Y-%m-%d')}.json"
    write_json(path, out)
    print(f"bench_main_job: {out['wall_s_total']} s, stages {out['stages_s']} -> {path}")
    if args.keep is None:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
