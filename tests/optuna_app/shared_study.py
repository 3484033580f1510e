"""Start several Optuna sweeps on one study at the same moment, then check the study.

Used by tests/test_optuna_storage.py, tests/test_postgres.py and .ci/run::

    python tests/optuna_app/shared_study.py --storage journal:///tmp/s/optuna.log \
        --work /tmp/s --workers 2 --n-trials 4 --app toy -- sleep_s=2

``--app toy`` sweeps tests/optuna_app/my_app.py, ``--app train`` runs
``python train.py -m hparams_search=optuna``; words after ``--`` are passed to every sweep. Each
sweep gets its own ``hydra.sweep.dir`` (``<work>/sweep<i>``). Checks: every sweep exits 0; the
study holds exactly ``n_trials`` counted trials (COMPLETE + PRUNED + FAIL, none interrupted,
none RUNNING); each trial that ran has one folder ``trial_<number>`` in exactly one sweep's
folder, holding its overrides; each sweep wrote its own ``optimization_results.yaml`` listing the
trials it ran, disjoint from the others'. Prints a JSON report; exits 1 if a check fails.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import optuna
from omegaconf import OmegaConf

REPO = Path(__file__).resolve().parents[2]
APPS = {
    "toy": [str(REPO / "tests" / "optuna_app" / "my_app.py"), "-m"],
    "train": [str(REPO / "train.py"), "-m", "hparams_search=optuna"],
}


def run(args: argparse.Namespace) -> tuple[dict, list[str]]:
    work = Path(args.work).resolve()
    work.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1")
    procs = []
    start = time.monotonic()
    for i in range(args.workers):
        command = [
            sys.executable,
            *APPS[args.app],
            f"hydra.sweeper.storage={args.storage}",
            f"hydra.sweeper.study_name={args.study}",
            f"hydra.sweeper.n_trials={args.n_trials}",
            f"hydra.sweep.dir={work}/sweep{i}",
            "hydra.sweep.subdir=trial_${hydra.job.num}",
            *args.overrides,
        ]
        log = open(work / f"sweep{i}.log", "w")  # noqa: SIM115 - closed after wait
        procs.append((subprocess.Popen(command, cwd=work, env=env, stdout=log, stderr=log), log))
    rcs = []
    for proc, log in procs:
        try:
            rcs.append(proc.wait(timeout=args.timeout))
        except subprocess.TimeoutExpired:
            proc.kill()
            rcs.append(proc.wait())
        log.close()
    wall = time.monotonic() - start

    problems: list[str] = []
    for i, rc in enumerate(rcs):
        if rc != 0:
            tail = (work / f"sweep{i}.log").read_text()[-3000:]
            problems.append(f"sweep{i} exited {rc}:\n{tail}")
    trials = optuna.load_study(study_name=args.study, storage=_storage(args.storage)).trials
    states = Counter(t.state.name for t in trials)
    counted = [
        t
        for t in trials
        if t.state.name in ("COMPLETE", "PRUNED", "FAIL") and not t.user_attrs.get("interrupted")
    ]
    if len(counted) != args.n_trials:
        problems.append(f"{len(counted)} counted trials, expected {args.n_trials}: {states}")
    if states.get("RUNNING"):
        problems.append(f"{states['RUNNING']} trial(s) left RUNNING")
    numbers = [t.number for t in trials]
    if len(set(numbers)) != len(numbers):
        problems.append(f"repeated trial numbers {numbers}")

    folders: dict[str, list[Path]] = {}
    for i in range(args.workers):
        for path in sorted((work / f"sweep{i}").glob("trial_*")):
            folders.setdefault(path.name, []).append(path)
    ran = [t for t in counted if "duplicate_of" not in t.user_attrs]
    for t in ran:
        where = folders.get(f"trial_{t.number}", [])
        if len(where) != 1:
            problems.append(f"trial {t.number} has {len(where)} folders: {where}")
            continue
        if Path(t.user_attrs.get("output_dir", "")) != where[0]:
            problems.append(f"trial {t.number}: output_dir {t.user_attrs.get('output_dir')}")
        saved = OmegaConf.load(where[0] / ".hydra" / "overrides.yaml")
        if sorted(saved) != sorted(t.user_attrs["overrides"]):
            problems.append(f"trial {t.number}: folder holds {list(saved)}")
    extra = set(folders) - {f"trial_{t.number}" for t in ran}
    if extra:
        problems.append(f"folders of no counted trial: {sorted(extra)}")

    per_sweep = []
    for i in range(args.workers):
        results = work / f"sweep{i}" / "optimization_results.yaml"
        if not results.is_file():
            problems.append(f"sweep{i} wrote no optimization_results.yaml")
            per_sweep.append([])
            continue
        per_sweep.append(list(OmegaConf.load(results).trials_run_here))
    flat = [n for run_here in per_sweep for n in run_here]
    if len(set(flat)) != len(flat) or set(flat) != {t.number for t in ran}:
        problems.append(f"trials_run_here {per_sweep} vs trials that ran {[t.number for t in ran]}")

    report = {
        "storage": args.storage.split("://")[0],
        "app": args.app,
        "workers": args.workers,
        "n_trials": args.n_trials,
        "wall_s": round(wall, 1),
        "return_codes": rcs,
        "states": dict(states),
        "counted": len(counted),
        "trials_per_sweep": per_sweep,
        "ok": not problems,
    }
    return report, problems


def _storage(url: str):
    if url.startswith("journal://"):
        from hydra_plugins.egofusion_optuna_sweeper.storage import open_storage

        return open_storage(url)
    return url


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--storage", required=True)
    parser.add_argument("--work", required=True)
    parser.add_argument("--study", default="shared")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--n-trials", type=int, default=4)
    parser.add_argument("--app", choices=sorted(APPS), default="toy")
    parser.add_argument("--timeout", type=float, default=900)
    parser.add_argument("overrides", nargs="*")
    report, problems = run(parser.parse_args())
    print(json.dumps(report))
    for problem in problems:
        print(f"FAILED: {problem}", file=sys.stderr)
    sys.exit(1 if problems else 0)


if __name__ == "__main__":
    main()
