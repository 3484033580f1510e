"""Where the main job's training epoch goes, on its real data, at each thread count.

    python benchmarks/bench_epoch.py [--threads 1,2] [--steps 16] [--repeats 3] [--out f.json]
        [hydra overrides ...]

Each thread count runs in a child process of its own (torch's intra-op pool is sized once per
process). ``threads=N`` sets torch's and OpenCV's threads as ``python train.py threads=N``
does, and ``branch_threads`` is resolved as train.py resolves it (``branch_threads=false`` times
the encoders one after the other). The child composes the default config (plus the
overrides), builds the data module on the synthetic world in the cache (generated first if
absent) and the LightningModule, takes ``--steps`` training and validation batches, and times
these arms, interleaved repetition by repetition (``egofusion.bench.timing``):

- ``loader``: ``--steps`` batches drawn from the training loader (``augment=strong``, the
  default ``num_workers``), no model;
- ``step``: ``--steps`` plain training steps on drawn batches: zero_grad, forward, loss,
  backward, AdamW (fused), as ``egofusion.bench.models.train_step``;
- ``fit``: ``Trainer.fit`` of one epoch of ``--steps`` batches from the real loader, with the
  pipeline's callbacks (checkpoints, progress bar), TensorBoard logger and atomic checkpoint
  writes, validation off: what a step of the main job costs, less validation;
- ``validation``: ``--steps`` validation batches: forward, loss, the module's validation
  metrics (its ``self.log`` calls left out: they need a running loop);
- the options, each ``fit`` with one suspect removed: ``fit_no_progress_bar`` (no progress
  bar), ``fit_cv2_one_thread`` (OpenCV's pool at one thread while it runs), ``fit_prefetched``
  (the drawn batches instead of the loader), ``fit_no_logger`` (no TensorBoard logger); each
  with its speed-up over ``fit``, paired per repetition;
- ``checkpoints``: the writes of one epoch end, ``last.ckpt`` (the full state) and ``best.ckpt``
  (weights only), atomic and fsynced as the run writes them.

From the medians, the epoch the main job runs: ``train_batches x fit / steps + val_batches x
validation / steps`` (``fit`` holds its own epoch-end writes once per ``--steps`` steps), next
to the parts: model steps, loader, Lightning and callbacks, validation.
``step_speedup_over_one_thread`` is the plain step's speed-up at each thread count. The CPU
(model and flags) and the 1-minute load at the start and the end are in the JSON's host block;
the machine should be otherwise idle. Writes ``docs/results/bench/epoch_<cpu>_<date>.json``
(``--out`` elsewhere).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _child(threads: int, steps: int, repeats: int, overrides: list[str]) -> dict:
    """In a fresh interpreter: every arm at ``threads`` threads; medians and per-repeat ms."""
    import cv2
    import torch
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig
    from lightning.pytorch.callbacks import ProgressBar
    from omegaconf import open_dict

    from egofusion import pipeline
    from egofusion.bench.models import batch_loader, optimizer_factory, train_step
    from egofusion.bench.stats import paired_ratios, spread
    from egofusion.bench.timing import interleaved_ms
    from egofusion.config_path import CONFIG_DIR
    from egofusion.training.module import pose_errors

    work = Path(tempfile.mkdtemp(prefix="bench_epoch_"))
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(
            "config",
            overrides=[f"threads={threads}", "+data.progress=false", *overrides],
            return_hydra_config=True,
        )
    with open_dict(cfg):
        cfg.hydra.runtime.output_dir = str(work)
        cfg.hydra.job.num = 0
    HydraConfig.instance().set_config(cfg)
    pipeline.configure_runtime(cfg)
    datamodule = pipeline.build_datamodule(cfg)
    datamodule.prepare_data()
    datamodule.setup("fit")
    module = pipeline.build_module(cfg)
    pipeline.configure_branch_threads(cfg, module.model)  # as train.py does
    train_batches = len(datamodule.train_dataloader())
    val_batches = len(datamodule.val_dataloader())

    def draw(loader, n):
        out, it = [], iter(loader)
        while len(out) < n:
            try:
                out.append(next(it))
            except StopIteration:
                it = iter(loader)
        return out

    train = draw(datamodule.train_dataloader(), steps)
    val = draw(datamodule.val_dataloader(), steps)
    optimizer = optimizer_factory()(params=module.parameters())

    def loader_arm():
        draw(datamodule.train_dataloader(), steps)

    def step_arm():
        module.train()
        for batch in train:
            train_step(module, module.loss, optimizer, batch)

    def fit_arm(progress_bar=True, cv2_threads: int | None = None, prefetched=False, logger=True):
        """One epoch of ``steps`` batches through the pipeline's trainer (validation off)."""

        def arm():
            before = cv2.getNumThreads()
            if cv2_threads is not None:
                cv2.setNumThreads(cv2_threads)
            try:
                callbacks = pipeline.build_callbacks(cfg)
                if not progress_bar:
                    callbacks = [c for c in callbacks if not isinstance(c, ProgressBar)]
                trainer = pipeline.build_trainer(
                    cfg,
                    work,
                    callbacks,
                    pipeline.build_logger(cfg) if logger else False,
                    max_epochs=1,
                    limit_train_batches=steps,
                    limit_val_batches=0,
                    enable_model_summary=False,
                    enable_progress_bar=progress_bar,
                )
                if prefetched:
                    trainer.fit(module, train_dataloaders=batch_loader(train))
                else:
                    trainer.fit(module, datamodule=datamodule)
            finally:
                cv2.setNumThreads(before)
            trainer_of["last"] = trainer

        return arm

    def validation_arm():
        # validation_step's work without its self.log calls (those need a running loop).
        module.eval()
        with torch.no_grad():
            for batch in val:
                out = module(batch)
                module._losses(out, batch["target"])
                trans, rot = pose_errors(out.pose, batch["target"])
                module.val_rpe_trans.update(trans)
                module.val_rpe_rot.update(rot)
        module.val_rpe_trans.reset()
        module.val_rpe_rot.reset()

    def checkpoints_arm():
        trainer = trainer_of["last"]
        trainer.save_checkpoint(work / "last.ckpt")
        trainer.save_checkpoint(work / "best.ckpt", weights_only=True)

    trainer_of: dict = {}
    fit_arm()()  # a trainer for the checkpoint arm before its warm-up
    arms = {
        "loader": loader_arm,
        "step": step_arm,
        "fit": fit_arm(),
        # the options: what the main job's fit costs without each suspect
        "fit_no_progress_bar": fit_arm(progress_bar=False),
        "fit_cv2_one_thread": fit_arm(cv2_threads=1),
        "fit_prefetched": fit_arm(prefetched=True),
        "fit_no_logger": fit_arm(logger=False),
        "validation": validation_arm,
        "checkpoints": checkpoints_arm,
    }
    ms = interleaved_ms(
        arms,
        repeats,
        warmup=1,
        progress=lambda r: print(f"threads {threads}: repeat {r}/{repeats}", file=sys.stderr),
    )
    per_step = {k: [x / steps for x in v] for k, v in ms.items() if k != "checkpoints"}
    options = {
        k: {
            **spread("ms", per_step[k]),
            **spread("speedup_over_fit", paired_ratios(ms["fit"], ms[k])),
        }
        for k in ms
        if k.startswith("fit_")
    }
    return {
        "threads": threads,
        "torch_threads": torch.get_num_threads(),
        "branch_threads": bool(getattr(module.model, "branch_threads", False)),
        "train_batches_per_epoch": train_batches,
        "val_batches_per_epoch": val_batches,
        "batch_size": int(cfg.data.batch_size),
        "input_hw": list(train[0]["rgb"].shape[-2:]),
        "ms_per_batch": {
            k: spread("ms", v) for k, v in per_step.items() if not k.startswith("fit_")
        },
        "fit_options": options,
        "checkpoints_ms": spread("ms", ms["checkpoints"]),
        "per_repeat_ms": {k: [round(x, 1) for x in v] for k, v in ms.items()},
    }


def epoch_model(child: dict, steps: int) -> dict:
    """The main job's epoch from the medians, in seconds, and its parts."""
    m = {k: v["ms"] for k, v in child["ms_per_batch"].items()}
    n_train, n_val = child["train_batches_per_epoch"], child["val_batches_per_epoch"]
    ckpt = child["checkpoints_ms"]["ms"]
    fit_steps = m["fit"] - ckpt / steps  # fit's own epoch-end writes taken out
    return {
        "epoch_s": round((n_train * fit_steps + ckpt + n_val * m["validation"]) / 1e3, 2),
        "parts_s": {
            "model_steps": round(n_train * m["step"] / 1e3, 2),
            "loader": round(n_train * m["loader"] / 1e3, 2),
            "lightning_and_callbacks": round(
                n_train * (fit_steps - m["step"] - m["loader"]) / 1e3, 2
            ),
            "checkpoint_writes": round(ckpt / 1e3, 2),
            "validation": round(n_val * m["validation"] / 1e3, 2),
        },
    }


def main(argv: list[str] | None = None) -> int:
    from egofusion.bench.report import publish
    from egofusion.bench.suite import host_info

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--threads", default="1,2", help="thread counts, one child process each")
    p.add_argument("--steps", type=int, default=16, help="batches per arm and repetition")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--out", type=Path, help="the JSON (default docs/results/bench/epoch_...)")
    p.add_argument("overrides", nargs="*", help="Hydra overrides of the main job's config")
    a = p.parse_args(argv)
    started = time.time()
    counts = [int(t) for t in a.threads.split(",") if t.strip()]
    host = host_info()
    result: dict = {
        "benchmark": "bench_epoch",
        "what": "the main job's training epoch by part, on its real data (default config)",
        "host": host,
        "steps_per_arm": a.steps,
        "repeats": a.repeats,
        "overrides": a.overrides,
        "by_threads": {},
    }
    for threads in counts:
        spec = json.dumps([threads, a.steps, a.repeats, a.overrides])
        code = (
            "import json, sys; sys.path.insert(0, sys.argv[2]); import bench_epoch as b; "
            "print('RESULT ' + json.dumps(b._child(*json.loads(sys.argv[1]))))"
        )
        env = dict(os.environ, OMP_NUM_THREADS=str(threads))
        proc = subprocess.run(
            [sys.executable, "-c", code, spec, str(Path(__file__).parent)],
            stdout=subprocess.PIPE,
            text=True,
            env=env,
            cwd=REPO,
            check=False,
        )
        lines = [x for x in proc.stdout.splitlines() if x.startswith("RESULT ")]
        if proc.returncode != 0 or not lines:
            print(proc.stdout[-2000:], file=sys.stderr)
            raise SystemExit(
                f"bench_epoch: the {threads}-thread child failed (rc {proc.returncode})"
            )
        child = json.loads(lines[-1][len("RESULT ") :])
        child["epoch"] = epoch_model(child, a.steps)
        result["by_threads"][str(threads)] = child
    one = result["by_threads"].get("1")
    if one:
        for child in result["by_threads"].values():
            child["step_speedup_over_one_thread"] = round(
                one["ms_per_batch"]["step"]["ms"] / child["ms_per_batch"]["step"]["ms"], 3
            )
    for t, child in result["by_threads"].items():
        e = child["epoch"]
        parts = ", ".join(f"{k} {v}" for k, v in e["parts_s"].items())
        print(f"{t} thread(s): epoch {e['epoch_s']} s ({parts})")
        for k, v in child["fit_options"].items():
            print(
                f"    {k}: {v['ms']:.0f} ms a batch, x{v['speedup_over_fit']:.3f} "
                f"[{v['speedup_over_fit_min']:.3f} .. {v['speedup_over_fit_max']:.3f}] over fit"
            )
    publish(result, "epoch", REPO / "docs" / "results" / "bench", out=a.out, started=started)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
