"""``egofusion-reproduce``: every folder under docs/results/, regenerated end to end by one command.

    egofusion-reproduce --list                      # each folder, its runs and its report command
    egofusion-reproduce optimizer batch_size        # runs (two one-thread lanes), then reports
    egofusion-reproduce all --lanes 2 --pool runs   # every study from one pool of runs
    egofusion-reproduce optimizer --dry-run         # print the commands only

A study is a list of run configurations (overrides) and the report that groups them. The runs
of all studies form one **pool**: a configuration shared by several studies (the defaults with
seeds 1-3 are AdamW's arm of the optimizer study, batch size 12's, intermediate fusion's and
float32's) is trained once and reported identically everywhere. Each run is ``python train.py
<overrides> hydra.run.dir=<pool>/<name>``, followed at once by the evaluation passes that read
its ``best.ckpt`` (the robustness studies). ``--lanes N`` runs N such jobs at once with
``threads=1`` each (on a 2-core CPU two one-thread jobs beat one two-thread job).

A finished job is **recorded**: its run folder and passes, without checkpoints (configs,
metrics, summaries, provenance, TensorBoard events, logs), are copied atomically into
``--records`` (default ``docs/results/runs/``, tracked by git). A recorded run is never run
again, so a study spans sessions and machines: commit the records as they land, and the next
``egofusion-reproduce`` (from the same commit: each record's provenance names it) runs only
what is missing. The reports read the records, so every published figure names the run
folder, command, commit and machine behind it. A recorded run whose passes are missing is
trained again where its checkpoint is gone (checkpoints stay in the ignored pool).

A killed run continues: where its unfinished folder holds a ``checkpoints/last.ckpt`` that this
run's configuration can continue, with its best checkpoint the one that state tracks
(``pipeline.resume.in_place_checkpoint``), the run resumes from it in the same folder and ends
as the uninterrupted run would, ``best.ckpt`` the best over both parts. Any other unfinished
folder is moved aside (``<name>.killed-<time>``, for its logs) and the run starts afresh.

Then each study's report is ``egofusion-report`` over copies of its records, written into
``docs/results/<study>/``. A study that needs hardware this CPU lacks (the precision study
needs native bf16: on an AVX2-only CPU bf16 is emulated about 400x slower) is refused unless
``--force``, and its published folder stays as it is.
"""

from __future__ import annotations

import argparse
import json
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
    "augment": "strong",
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
        # the fourth arm trains on the randomized world (with the default augmentation) and tests
        # on the default world's 09/10
        (*_arms("augment", ("none", "dissertation", "strong")), {"data.world": "randomized"}),
        evaluate=(TABLE_4_3, "degrade_scales=[1,2]"),
        note="training augmentation and the randomized world, each arm under Table 4.3's "
        "degradations at 1x and 2x",
    ),
    "deepvo_augmentation": Study(
        # DeepVO's strong arm is the default augmentation: fusion_vs_deepvo's DeepVO runs
        ({"fusion": "deepvo", "augment": "dissertation"}, {"fusion": "deepvo"}),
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


#: What a record leaves out: the checkpoints (tens of MB a run; they stay in the pool) and
#: the figures (plots/, and the images in the TensorBoard events: :func:`_scalar_events`),
#: which the run folder in the pool keeps; the reports read neither.
RECORD_IGNORE = ("checkpoints", "*.ckpt", "plots", "*.png")


def _record_ignore(folder: str, names: list[str]) -> set[str]:
    """:data:`RECORD_IGNORE`, and the degraded passes' trajectories
    (``robustness/<degradation>/predictions/``: 18 files, 2.5 MB a pass, which no report
    reads; their metrics stay). The clean test's predictions stay in every record."""
    import shutil

    skip = set(shutil.ignore_patterns(*RECORD_IGNORE)(folder, names))
    if Path(folder).parent.name == "robustness" and "predictions" in names:
        skip.add("predictions")
    return skip


def _scalar_events(src: Path, dest: Path, drop: bytes | None = None) -> None:
    """Copy the TensorBoard events file ``src`` to ``dest`` (which may be ``src``) with its
    image summaries left out, and those values whose bytes hold ``drop`` (the hparams text
    that names a run's absolute paths); each other event byte for byte: the curves and test
    scalars stay, at a tenth of the size."""
    from tensorboard.backend.event_processing.event_file_loader import RawEventFileLoader
    from tensorboard.compat.proto import event_pb2
    from tensorboard.summary.writer.record_writer import RecordWriter

    def dropped(v) -> bool:
        return v.HasField("image") or (drop is not None and drop in v.SerializeToString())

    raws = list(RawEventFileLoader(str(src)).Load())
    with open(dest, "wb") as f:
        writer = RecordWriter(f)
        for raw in raws:
            event = event_pb2.Event.FromString(raw)
            if event.HasField("summary") and any(dropped(v) for v in event.summary.value):
                keep = [v for v in event.summary.value if not dropped(v)]
                if not keep:
                    continue
                del event.summary.value[:]
                event.summary.value.extend(keep)
                raw = event.SerializeToString()
            writer.write(raw)


def _copy_record_file(src: str, dest: str) -> None:
    if Path(src).name.startswith("events.out.tfevents."):
        try:
            return _scalar_events(Path(src), Path(dest))
        except Exception:  # a truncated file of a killed run: copied as it is
            pass
    import shutil

    shutil.copy2(src, dest)


#: The text files of a record whose absolute paths :func:`_relative_paths` rewrites.
RECORD_TEXT = (".yaml", ".log", ".md", ".csv", ".json")


def _relative_paths(folder: Path, run: Path, root: Path) -> None:
    """In the text files of the record ``folder``, the run folder's absolute path becomes
    ``.`` and the checkout the run was launched from becomes ``<checkout>``: a record names
    no machine's folders (Hydra's configs and logs hold absolute paths)."""
    pairs = [(str(run.resolve()), "."), (str(root.resolve()), "<checkout>")]
    for path in folder.rglob("*"):
        if path.name.startswith("events.out.tfevents.") and path.is_file():
            try:
                _scalar_events(path, path, drop=str(root.resolve()).encode())
            except Exception:  # a truncated file of a killed run: left as it is
                pass
            continue
        if path.suffix not in RECORD_TEXT or not path.is_file():
            continue
        text = path.read_text(encoding="utf-8", errors="surrogateescape")
        new = text
        for old, short in pairs:
            new = new.replace(old, short)
        if new != text:
            path.write_text(new, encoding="utf-8", errors="surrogateescape")


def record(src: Path, records: Path, name: str, root: Path | None = None) -> Path:
    """Copy the finished run folder ``src`` without checkpoints and figures to
    ``records/name``, atomically: into a temporary sibling, then renamed over the old record
    (a killed copy leaves only the temporary folder, which the next record replaces). Paths
    under ``root`` (default: the working directory the runs were launched from) are written
    relative (:func:`_relative_paths`)."""
    import shutil

    dest = records / name
    tmp = records / f".{name}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    records.mkdir(parents=True, exist_ok=True)
    shutil.copytree(src, tmp, ignore=_record_ignore, copy_function=_copy_record_file)
    _relative_paths(tmp, src, root if root is not None else Path.cwd())
    if dest.exists():
        old = records / f".{name}.old-{os.getpid()}"
        os.replace(dest, old)
        os.replace(tmp, dest)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, dest)
    return dest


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


@dataclass
class _Job:
    """One training run and the evaluation passes that read its checkpoint: what is left to
    run of them (``train`` None: the run is recorded or complete in the pool with its
    checkpoint), and the passes still to run and record. ``resume``: the training continues
    the killed run in its folder (``train`` holds its ``ckpt_path``); ``why``: why it does, or
    why an unfinished folder is moved aside instead."""

    name: str
    train: list[str] | None
    evals: dict[str, list[str]]
    resume: bool = False
    why: str = ""


def _train_config(overrides: Sequence[str], run_dir: Path) -> dict:
    """The resolved config of ``train.py <overrides>`` run in ``run_dir``, as its checkpoints
    store it (composed here, without Hydra's own node, to compare with a killed run's)."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import OmegaConf, open_dict

    from egofusion.config_path import CONFIG_DIR

    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
            ours = [o for o in overrides if not o.lstrip("+~").startswith("hydra.")]
            cfg = compose("config", overrides=ours, return_hydra_config=True)
        with open_dict(cfg):
            cfg.hydra.runtime.output_dir = str(Path(run_dir).resolve())
        HydraConfig.instance().set_config(cfg)  # ${hydra:runtime.output_dir} in callbacks
        with open_dict(cfg):
            del cfg["hydra"]
        return OmegaConf.to_container(cfg, resolve=True)
    finally:
        GlobalHydra.instance().clear()
        HydraConfig.instance().cfg = None


def _continuation(run_dir: Path, overrides: Sequence[str]) -> tuple[Path | None, str]:
    """The ``last.ckpt`` an unfinished run folder continues from in place, or None; and why."""
    from egofusion.pipeline.resume import in_place_checkpoint

    if not (run_dir / "checkpoints" / "last.ckpt").is_file():
        return None, "no checkpoints/last.ckpt"
    try:
        config = _train_config(overrides, run_dir)
    except Exception as err:  # noqa: BLE001 - the run itself will say what is wrong
        return None, f"its configuration does not compose ({type(err).__name__}: {err})"
    return in_place_checkpoint(run_dir, config)


def _jobs(
    jobs: Mapping[str, list[str]],
    evals: Mapping[str, tuple],
    pool: Path,
    records: Path,
    lanes: int,
    extra,
) -> list[_Job]:
    todo = []
    for name, overrides in jobs.items():
        passes = {
            n: _eval_command(_folder(pool, run), o, _folder(pool, n), lanes, extra)
            for n, (run, o) in evals.items()
            if run == name and not _complete(_folder(records, n), eval_pass=True)
        }
        in_pool = _complete(_folder(pool, name))
        ckpt = (_folder(pool, name) / "checkpoints" / "best.ckpt").is_file()
        recorded = _complete(_folder(records, name))
        if recorded and not passes:
            continue
        # a pass reads the checkpoint, which only the pool keeps: train again where it is gone
        needs_training = not (in_pool and ckpt) if passes else not (in_pool or recorded)
        cmd = _train_command(overrides, _folder(pool, name), lanes, extra)
        job = _Job(name, cmd if needs_training else None, passes)
        if needs_training and _folder(pool, name).exists():  # an unfinished (killed) run
            last, job.why = _continuation(_folder(pool, name), [*overrides, *extra])
            if last is not None:
                cmd.append(f"ckpt_path={_quoted(last)}")
                job.resume = True
        todo.append(job)
    return todo


def _run_all(
    jobs: Mapping[str, list[str]],
    pool: Path,
    lanes: int,
    extra,
    dry: bool,
    log,
    evals: Mapping[str, tuple] | None = None,
    records: Path | None = None,
):
    """Each training run not yet recorded, then its evaluation passes, then its record,
    ``lanes`` jobs at a time."""
    evals = evals or {}
    records = records if records is not None else pool
    todo = _jobs(jobs, evals, pool, records, lanes, extra)
    n_train = sum(j.train is not None for j in todo)
    n_resume = sum(j.resume for j in todo)
    n_eval = sum(len(j.evals) for j in todo)
    log(
        f"{len(jobs)} runs in the pool, {len(jobs) - n_train} complete, {n_train} to run"
        + (f" ({n_resume} continuing a killed run)" if n_resume else "")
        + f"; {len(evals)} evaluation passes, {len(evals) - n_eval} complete, {n_eval} to run"
    )
    env = dict(os.environ)
    if lanes > 1:
        env["OMP_NUM_THREADS"] = "1"

    def step(name: str, cmd: list[str], resume: bool = False, why: str = "") -> bool:
        log(f"run {name}: python {shlex.join(cmd[1:])}")
        out = _folder(pool, name)
        if resume:
            log(f"continuing the killed run {name} in {out} from its {why}")
        elif out.exists():
            # an unfinished (killed) run's folder that can't be continued: its best.ckpt would
            # make the new run's best-v1.ckpt and stay what the passes read, its stale files
            # would be recorded; kept aside, for its logs
            aside = out.with_name(f"{out.name}.killed-{time.strftime('%Y%m%d-%H%M%S')}")
            log(
                f"moving the unfinished {out} aside to {aside.name}, a fresh run"
                + (f" ({why})" if why else "")
            )
            if not dry:
                os.replace(out, aside)
        if dry:
            return True
        t0 = time.time()
        out.mkdir(parents=True, exist_ok=True)
        with open(out / "reproduce.log", "ab") as f:
            rc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, env=env).returncode
        if rc:
            log(f"failed {name} (exit {rc}): see {out / 'reproduce.log'}")
            return False
        log(f"done {name} in {time.time() - t0:.0f} s")
        return True

    def one(job: _Job) -> list[str]:
        if job.train is not None:
            if not step(job.name, job.train, job.resume, job.why):
                return [job.name, *job.evals]
            if not dry and records != pool:
                record(_folder(pool, job.name), records, job.name)
        elif not dry and records != pool and not _complete(_folder(records, job.name)):
            record(_folder(pool, job.name), records, job.name)
        failed = []
        for name, cmd in job.evals.items():
            if not step(name, cmd):
                failed.append(name)
            elif not dry and records != pool:
                record(_folder(pool, name), records, name)
        if not dry and (job.train is not None or job.evals) and records != pool:
            log(f"recorded {job.name} in {records}")
        return failed

    failed: list[str] = []
    with ThreadPoolExecutor(max(1, lanes)) as ex:
        for names in ex.map(one, todo):
            failed += names
    return failed


def _with_training(trained: Path, copy: Path) -> None:
    """An evaluation pass's copy gets the ``summary.json`` and TensorBoard events of the run it
    evaluated (the events in ``training/``): the pass tests that run's ``best.ckpt``, so the
    report's val/score and loss columns are that checkpoint's."""
    import shutil

    if (trained / "summary.json").is_file() and not (copy / "summary.json").exists():
        shutil.copy2(trained / "summary.json", copy / "summary.json")
    events = sorted(trained.glob("events.out.tfevents.*"))
    if events:
        (copy / "training").mkdir(exist_ok=True)
        for f in events:
            shutil.copy2(f, copy / "training" / f.name)


def _report(study: str, source: Path, out_root: Path, work: Path, dry: bool, log, seeds) -> None:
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

    # Copies of the records, named by run (an evaluation pass without its study prefix), fresh
    # each time so that a rerun of a run is what the report sees.
    shutil.rmtree(runs, ignore_errors=True)
    runs.mkdir(parents=True)
    for name in names:
        copy = runs / name.removeprefix(f"{study}__")
        shutil.copytree(_folder(source, name), copy, ignore=shutil.ignore_patterns(*RECORD_IGNORE))
        if s.evaluate:
            _with_training(_folder(source, copy.name), copy)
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
    p.add_argument(
        "--pool",
        type=Path,
        default=Path("outputs/reproduce/runs"),
        help="where runs train, checkpoints included (default outputs/reproduce/runs)",
    )
    p.add_argument(
        "--records",
        type=Path,
        default=Path("docs/results/runs"),
        help="where finished runs are recorded without checkpoints, the reports' source; "
        "commit them (default docs/results/runs; the pool itself with --records-in-pool)",
    )
    p.add_argument(
        "--records-in-pool", action="store_true", help="no separate records: the pool is read"
    )
    p.add_argument(
        "--no-report", action="store_true", help="runs and records only (a study in progress)"
    )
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
        for folder in ("bench", "imu_drift"):
            print(f"docs/results/{folder}/  (measurements: each file the command it records)")
            for name, command in _recorded_commands(args.out / folder):
                print(f"    {name}: {command}")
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
    records = args.pool if args.records_in_pool else args.records
    runs = plan(names, seeds)
    failed = _run_all(runs, args.pool, args.lanes, extra, args.dry_run, log, evals, records)
    if failed:
        log(f"{len(failed)} runs failed ({', '.join(failed)}): see reproduce.log in their folders")
        return 1
    if args.no_report:
        return 0
    work = args.pool.parent / "reports"
    for study in names:
        _report(study, records, args.out, work, args.dry_run, log, seeds)
    _refresh_docs(args.out, args.dry_run, log)
    return 0


def _recorded_commands(folder: Path) -> list[tuple[str, str]]:
    """(file name, the command its provenance or ``command`` key records) for each JSON in a
    folder of measurements; "not recorded" where the file predates the provenance block."""
    out = []
    for path in sorted(folder.glob("*.json")):
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            out.append((path.name, "unreadable"))
            continue
        command = data.get("command") or (data.get("provenance") or {}).get("command")
        out.append((path.name, command or "not recorded"))
    return out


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
