"""``lightning_over_plain``: ``EgomotionModule`` under ``lightning.Trainer`` vs a plain loop.

Same model (deep copies of one initialisation), batches, loss, optimiser, resolution (the CPU
preset's 27x144), thread count and number of steps on both sides; progress bar, logger,
checkpointing and model summary are off on the Lightning side. Both sides get one untimed
process-wide warm-up run, then ``warmup_batches`` untimed batches in every repetition. The
repetitions alternate the order of the two sides; each side's rate in a repetition is the batch
size over its median per-batch period, so a burst of load from another process spoils a few
periods rather than the repetition, and the figure is the median (and range) of the per-
repetition ratios.
"""

from __future__ import annotations

import copy
import gc
import logging
import time
import warnings
from typing import Any

from egofusion.bench.models import (
    batch_loader,
    build_model,
    crop_hw,
    optimizer_factory,
    pose_loss,
    random_batch,
    train_step,
)
from egofusion.bench.settings import BenchSettings
from egofusion.bench.stats import median, paired_ratios, spread

__all__ = ["measure_lightning_over_plain", "plain_rate", "lightning_rate"]


def _rates(n: int, starts: list[float], t_end: float, t_start: float, threads: int):
    """Samples/s over the timed batches, and the per-batch periods (start to next start)."""
    periods = [b - a for a, b in zip(starts, starts[1:] + [t_end], strict=True)]
    batch = n / len(starts)
    return {
        "samples_per_s": batch / median(periods),
        "samples_per_s_total_time": n / (t_end - starts[0]),
        "periods_s": periods,
        "batch_size": batch,
        "wall_s": t_end - t_start,
        "threads": threads,
    }


def plain_rate(model, batches, warmup: int) -> dict[str, Any]:
    """A plain PyTorch training loop over ``batches``; batches ``warmup..`` are timed."""
    import torch

    loss_fn = pose_loss()
    optimizer = optimizer_factory()(params=model.parameters())
    model.train()
    n, starts = 0, []
    t_start = time.perf_counter()
    for i, batch in enumerate(batch_loader(batches)):
        if i >= warmup:
            starts.append(time.perf_counter())  # batch fetched, as Lightning's batch_start
            n += batch["target"].shape[0]
        train_step(model, loss_fn, optimizer, batch)
    t_end = time.perf_counter()
    return _rates(n, starts, t_end, t_start, torch.get_num_threads())


def lightning_rate(model, batches, warmup: int) -> dict[str, Any]:
    """``Trainer.fit`` of ``EgomotionModule`` over the same batches, timed by a callback."""
    import lightning.pytorch as pl
    import torch

    from egofusion.training.module import EgomotionModule

    class StepTimer(pl.Callback):
        """Times batches ``warmup..end`` the way the plain loop does (batch fetched -> done)."""

        def __init__(self) -> None:
            self.starts: list[float] = []
            self.t1 = 0.0
            self.n = 0
            self.threads = 0

        def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
            if batch_idx >= warmup:
                self.starts.append(time.perf_counter())
                self.n += batch["target"].shape[0]
                self.threads = torch.get_num_threads()

        def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
            if batch_idx >= warmup:
                self.t1 = time.perf_counter()

    module = EgomotionModule(model=model, loss=pose_loss(), optimizer=optimizer_factory())
    timer = StepTimer()
    trainer = pl.Trainer(
        accelerator="cpu",
        devices=1,
        precision="32-true",
        max_epochs=1,
        limit_train_batches=len(batches),
        limit_val_batches=0,
        num_sanity_val_steps=0,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        callbacks=[timer],
    )
    t_start = time.perf_counter()
    trainer.fit(module, train_dataloaders=batch_loader(batches))
    return _rates(timer.n, timer.starts, timer.t1, t_start, timer.threads)


def measure_lightning_over_plain(s: BenchSettings) -> dict[str, Any]:
    """Training samples/s, EgomotionModule + Trainer.fit vs a plain loop; interleaved reps."""
    import torch

    hw = crop_hw(s.cpu_size, s.cpu_scale)
    batches = [random_batch(s.batch_size, hw, seed=i) for i in range(s.train_batches)]
    torch.manual_seed(0)
    init = build_model(s.encoder)
    sides = {"plain": plain_rate, "lightning": lightning_rate}
    runs: dict[str, list[dict[str, Any]]] = {"plain": [], "lightning": []}
    for logger_name in ("lightning.pytorch", "lightning.fabric"):
        logging.getLogger(logger_name).setLevel(logging.ERROR)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no val loader", "few workers": expected here
        for fn in sides.values():  # process-wide warm-up of both code paths, untimed
            fn(copy.deepcopy(init), batches[: s.warmup_batches + 1], s.warmup_batches)
        # Alternate the order so neither side always runs right after the other's warm state.
        for r in range(s.lightning_repeats):
            for name in list(sides) if r % 2 == 0 else list(sides)[::-1]:
                model = copy.deepcopy(init)
                gc.collect()
                runs[name].append(sides[name](model, batches, s.warmup_batches))
    plain, light = runs["plain"], runs["lightning"]
    threads = {x["threads"] for x in plain + light}
    if len(threads) != 1:
        raise RuntimeError(f"lightning_over_plain: the two sides ran with {threads} threads")
    per_rep = paired_ratios(
        [x["samples_per_s"] for x in light], [x["samples_per_s"] for x in plain]
    )
    per_rep_total = paired_ratios(
        [x["samples_per_s_total_time"] for x in light],
        [x["samples_per_s_total_time"] for x in plain],
    )
    # The fixed cost Lightning (and EgomotionModule's self.log calls) adds to every step.
    overhead_ms = [
        1e3 * (median(a["periods_s"]) - median(b["periods_s"]))
        for a, b in zip(light, plain, strict=True)
    ]
    return {
        **spread("lightning_over_plain", per_rep),
        **spread("lightning_overhead_ms_per_step", overhead_ms),
        "lightning_samples_per_s": median(x["samples_per_s"] for x in light),
        "plain_samples_per_s": median(x["samples_per_s"] for x in plain),
        "plain_samples_per_s_per_repeat": [x["samples_per_s"] for x in plain],
        "per_repeat_ratio": [round(x, 4) for x in per_rep],
        **spread("lightning_over_plain_total_time", per_rep_total),
        "lightning_periods_s": [[round(t, 4) for t in x["periods_s"]] for x in light],
        "plain_periods_s": [[round(t, 4) for t in x["periods_s"]] for x in plain],
        "lightning_wall_s": [round(x["wall_s"], 3) for x in light],
        "plain_wall_s": [round(x["wall_s"], 3) for x in plain],
        "threads": threads.pop(),
        "batch_size": s.batch_size,
        "input_hw": list(hw),
        "batches_per_repeat": s.train_batches,
        "timed_batches": s.train_batches - s.warmup_batches,
        "repeats": s.lightning_repeats,
        "encoder": s.encoder,
    }
