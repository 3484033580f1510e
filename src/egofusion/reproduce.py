"""``egofusion-reproduce``: every folder under docs/results/, regenerated end to end by one command.

    egofusion-reproduce --list                      # each folder, its runs and its report command
    egofusion-reproduce optimizer batch_size        # runs (two one-thread lanes), then reports
    egofusion-reproduce all --lanes 2 --pool runs   # every study from one pool of runs
    egofusion-reproduce optimizer --dry-run         # print the commands only

A study is a list of run configurations (overrides) and the report that groups them. The runs
of all studies form one **pool**: a configuration shared by several studies (the defaults with
seeds 1-3 are AdamW's arm of the optimizer study, batch size 12's, intermediate fusion's and
float32's) is trained once and reported identically everywhere. Each run is ``python train.py
<overrides> hydra.run.dir=<pool>/<name>``; a run whose folder already holds its metrics and
summary is kept, so a killed reproduction resumes where it stopped. ``--lanes N`` runs N jobs at
once with ``threads=1`` each (on a 2-core CPU two one-thread jobs beat one two-thread job).
Then each study's report is ``egofusion-report`` over copies of its runs (without checkpoints),
written into
``docs/results/<study>/``. A study that needs hardware this CPU lacks (the precision study
needs native bf16: on an AVX2-only CPU bf16 is emulated about 400x slower) is refused unless
``--force``, and its published folder stays as it is.
"""

from __future__ import annotations

import argparse
import os
import shlex
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["STUDIES", "Study", "main", "run_name", "plan"]

SEEDS = (1, 2, 3)
#: The default of every swept key: a run's name leaves these out, so that the same
#: configuration has one name in every study.
DEFAULTS: dict[str, str] = {
    "optimizer": "adamw",
    "data.batch_size": "12",
    "fusion": "intermediate",
    "trainer.precision": "32-true",
    "augment": "dissertation",
    "temporal": "none",
    "data.modalities": "[rgb,flow,depth]",
    "data.world": "default",
}
#: The four degradations of the dissertation's Table 4.3.
TABLE_4_3 = "degrade=[brightness_contrast,noise,blur,depth_noise]"


@dataclass(frozen=True)
class Study:
    """One published folder: the configurations it compares and how its report groups them."""

    arms: tuple[dict[str, str], ...]
    group_by: str | None = None
    needs: str | None = None  # "bf16": native bf16 (hardware.native_precision)
    # overrides of an ``eval.py`` pass over each trained run's best.ckpt (the robustness
    # study): the study reports those passes, and the runs they read stay shared
    evaluate: tuple[str, ...] = ()
    note: str = ""
    seeds: tuple[int, ...] = field(default=SEEDS)

    def runs(self) -> list[dict[str, str]]:
        return [{**arm, "seed": str(s)} for arm in self.arms for s in self.seeds]


def _arms(key: str, values: Sequence[str]) -> tuple[dict[str, str], ...]:
    return tuple({key: v} for v in values)


STUDIES: dict[str, Study] = {
    "optimizer": Study(_arms("optimizer", ("adamw", "sgd")), group_by="optimizer"),
    "batch_size": Study(_arms("data.batch_size", ("8", "12", "16")), group_by="data.batch_size"),
    "fusion_vs_deepvo": Study(_arms("fusion", ("intermediate", "deepvo")), group_by="fusion"),
    "precision": Study(
        _arms("trainer.precision", ("32-true", "bf16-mixed")),
        group_by="trainer.precision",
        needs="bf16",
        note="needs native bf16 (AMX or AVX-512 BF16)",
    ),
    "robustness": Study(
        ({},),
        evaluate=(TABLE_4_3,),
        note="the default model (its runs shared) under the four degradations of Table 4.3",
    ),
    "augmentation": Study(
        # the fourth arm trains on the randomized world and tests on the default world's 09/10
        (*_arms("augment", ("none", "dissertation", "strong")), {"data.world": "randomized"}),
        evaluate=(TABLE_4_3, "degrade_scales=[1,2]"),
        note="training augmentation and the randomized world, each arm under Table 4.3's "
        "degradations at 1x and 2x",
    ),
    "deepvo_augmentation": Study(
        ({"fusion": "deepvo"}, {"fusion": "deepvo", "augment": "strong"}),
        group_by="augment",
        note="DeepVO with the dissertation's and strong augmentation (its transfer to 09/10)",
    ),
    "imu": Study(
        _arms("data.modalities", ("[rgb,flow,depth]", "[rgb,flow,depth,imu]", "[imu]")),
        group_by="data.modalities",
    ),
    "temporal": Study(_arms("temporal", ("none", "gru", "transformer")), group_by="temporal"),
}


def run_name(overrides: Mapping[str, str]) -> str:
    """``optimizer=sgd,seed=1``: the overrides that differ from :data:`DEFAULTS`, sorted."""
    items = sorted((k, v) for k, v in overrides.items() if DEFAULTS.get(k) != v)
    return ",".join(f"{k}={v}" for k, v in items) or "defaults"


def plan(names: Sequence[str], seeds: Sequence[int] | None = None) -> dict[str, list[str]]:
    """run name -> its overrides, for the union of the named studies' training runs."""
    from dataclasses import replace

    out: dict[str, list[str]] = {}
    for study in names:
        s = STUDIES[study]
        if seeds is not None:
            s = replace(s, seeds=tuple(seeds))
        for run in s.runs():
            out.setdefault(run_name(run), [f"{k}={v}" for k, v in run.items()])
    return out


def evaluations(names: Sequence[str], seeds: Sequence[int] | None = None) -> dict[str, tuple]:
    """eval name (``<study>__<run>``) -> (the trained run it reads, its overrides): the run's
    own overrides (so the pass records its arm and seed for the report's grouping), then the
    study's evaluation overrides."""
    out: dict[str, tuple[str, list[str]]] = {}
    for study in names:
        if STUDIES[study].evaluate:
            for run, overrides in plan([study], seeds).items():
                out[f"{study}__{run}"] = (run, [*overrides, *STUDIES[study].evaluate])
    return out


def _folder(pool: Path, name: str) -> Path:
    return pool / name


def _complete(run_dir: Path, eval_pass: bool = False) -> bool:
    done = "provenance.json" if eval_pass else "summary.json"
    return (run_dir / "metrics.json").is_file() and (run_dir / done).is_file()


def _quoted(path: Path) -> str:
    """A path as a Hydra override value: quoted, since run names hold ``=`` and ``,``."""
    text = str(path).replace("\\", "\\\\").replace("'", "\\'")
    return f"'{text}'"


def _train_command(overrides: Sequence[str], run_dir: Path, lanes: int, extra: Sequence[str]):
    cmd = [sys.executable, "-m", "egofusion.train", *overrides]
    cmd.append(f"hydra.run.dir={_quoted(run_dir)}")
    cmd += list(extra)
    if lanes > 1:
        cmd.append("threads=1")
    return cmd


def _eval_command(run: Path, overrides: Sequence[str], out: Path, lanes: int, extra):
    ckpt = run / "checkpoints" / "best.ckpt"
    cmd = [sys.executable, "-m", "egofusion.eval", f"ckpt_path={_quoted(ckpt)}", *overrides]
    cmd += [f"hydra.run.dir={_quoted(out)}", *extra]
    if lanes > 1:
        cmd.append("threads=1")
    return cmd


def _run_all(
    jobs: Mapping[str, list[str]],
    pool: Path,
    lanes: int,
    extra,
    dry: bool,
    log,
    evals: Mapping[str, tuple] | None = None,
):
    """The training runs not yet complete, then the evaluation passes, ``lanes`` at a time."""
    failed = _in_lanes(
        {n: _train_command(o, _folder(pool, n), lanes, extra) for n, o in jobs.items()
         if not _complete(_folder(pool, n))},
        len(jobs), pool, lanes, dry, log, "runs",
    )  # fmt: skip
    if failed or not evals:
        return failed
    cmds = {
        n: _eval_command(_folder(pool, run), o, _folder(pool, n), lanes, extra)
        for n, (run, o) in evals.items()
        if not _complete(_folder(pool, n), eval_pass=True)
    }
    return _in_lanes(cmds, len(evals), pool, lanes, dry, log, "evaluation passes")


def _in_lanes(todo: Mapping[str, list[str]], total: int, pool, lanes, dry, log, what: str):
    log(f"{total} {what} in the pool, {total - len(todo)} complete, {len(todo)} to run")
    env = dict(os.environ)
    if lanes > 1:
        env["OMP_NUM_THREADS"] = "1"

    def one(name: str) -> tuple[str, int, float]:
        cmd = todo[name]
        log(f"run {name}: python {shlex.join(cmd[1:])}")
        if dry:
            return name, 0, 0.0
        t0 = time.time()
        out = _folder(pool, name)
        out.mkdir(parents=True, exist_ok=True)
        with open(out / "reproduce.log", "ab") as f:
            rc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, env=env).returncode
        return name, rc, time.time() - t0

    failed = []
    with ThreadPoolExecutor(max(1, lanes)) as ex:
        for name, rc, wall in ex.map(one, list(todo)):
            if rc:
                failed.append(name)
            elif not dry:
                log(f"done {name} in {wall:.0f} s")
    return failed


def _report(study: str, pool: Path, out_root: Path, work: Path, dry: bool, log, seeds) -> None:
    s = STUDIES[study]
    names = list(evaluations([study], seeds) if s.evaluate else plan([study], seeds))
    runs = work / study
    cmd = ["egofusion-report", str(runs), "--out", str(out_root / study)]
    if s.group_by:
        cmd += ["--group-by", s.group_by]
    log(f"report {study}: {shlex.join(cmd)}")
    if dry:
        return
    import shutil

    # Copies without checkpoints (the report reads configs, metrics, events and summaries),
    # fresh each time so that a rerun of a pool run is what the report sees.
    shutil.rmtree(runs, ignore_errors=True)
    runs.mkdir(parents=True)
    for name in names:
        shutil.copytree(
            _folder(pool, name),
            runs / name.removeprefix(f"{study}__"),
            ignore=shutil.ignore_patterns("checkpoints", "*.ckpt"),
        )
    from egofusion.report.cli import main as report_main

    if report_main(cmd[1:]) != 0:
        raise SystemExit(f"egofusion-reproduce: the report of {study} failed")


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="egofusion-reproduce",
        description="Every folder under docs/results/, regenerated end to end by one command.",
    )
    p.add_argument(
        "studies",
        nargs="*",
        help=f"all, or any of: {', '.join(STUDIES)}; key=value arguments are overrides that "
        "every run adds (e.g. +debug=tiny for a seconds-long check of the machinery)",
    )
    p.add_argument("--list", action="store_true", help="each folder, its runs and report")
    p.add_argument("--lanes", type=int, default=2, help="runs at once (threads=1 each if > 1)")
    p.add_argument("--pool", type=Path, default=Path("outputs/reproduce/runs"))
    p.add_argument("--out", type=Path, default=Path("docs/results"))
    p.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    p.add_argument("--force", action="store_true", help="run studies whose hardware is missing")
    p.add_argument("--seeds", default=None, help="seeds of every arm (default 1,2,3)")
    args = p.parse_intermixed_args(argv)
    extra = [a for a in args.studies if "=" in a]
    asked = [a for a in args.studies if "=" not in a]
    names = list(STUDIES) if "all" in asked else asked

    def log(msg: str) -> None:
        # one write per line: lanes log from threads, and print's two writes would interleave
        sys.stdout.write(f"[egofusion-reproduce {time.strftime('%H:%M:%S')}] {msg}\n")
        sys.stdout.flush()

    if args.list or not names:
        for study, s in STUDIES.items():
            runs = ", ".join(plan([study]))
            if s.evaluate:
                runs += f"; then eval.py {' '.join(s.evaluate)} on each"
            print(f"docs/results/{study}/  ({s.note or 'runs: ' + str(len(s.runs()))})")
            print(f"    runs: {runs}")
            print(f"    egofusion-reproduce {study}")
        print("docs/results/bench/  egofusion-bench --quick --json docs/results/bench/<name>.json")
        return 0
    unknown = [n for n in names if n not in STUDIES]
    if unknown:
        p.error(f"unknown studies {unknown}; the studies are {', '.join(STUDIES)}")
    from egofusion.hardware import native_precision

    for study in list(names):
        needs = STUDIES[study].needs
        if needs and not native_precision(needs) and not args.force:
            log(
                f"skip {study}: {STUDIES[study].note}; its published folder stays (--force runs it)"
            )
            names.remove(study)
    seeds = [int(s) for s in args.seeds.split(",")] if args.seeds else None
    evals = evaluations(names, seeds)
    failed = _run_all(plan(names, seeds), args.pool, args.lanes, extra, args.dry_run, log, evals)
    if failed:
        log(f"{len(failed)} runs failed ({', '.join(failed)}): see reproduce.log in their folders")
        return 1
    work = args.pool.parent / "reports"
    for study in names:
        _report(study, args.pool, args.out, work, args.dry_run, log, seeds)
    _refresh_docs(args.out, args.dry_run, log)
    return 0


def _refresh_docs(out: Path, dry: bool, log) -> None:
    """Where the reports went into a checkout's docs/results/, rewrite the README and docs
    tables generated from them (egofusion.report.docs_tables), so that no page quotes an old
    figure."""
    repo = out.resolve().parent.parent
    if out.resolve() != (repo / "docs" / "results") or not (repo / "README.md").is_file():
        return
    log(f"docs: python -m egofusion.report.docs_tables --write --root {repo}")
    if not dry:
        from egofusion.report.docs_tables import main as docs_main

        docs_main(["--write", "--root", str(repo)])


if __name__ == "__main__":
    raise SystemExit(main())
