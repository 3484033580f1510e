"""The LightningModule: wraps any egomotion network built from injected parts.

Sits between the models (plain ``nn.Module``s returning a ``PoseOutput``) and the entry points.
It owns the loss (eq. 3.1), the optimiser and the plateau scheduler (Table 4.1), the logging
that TensorBoard shows, the comparison metric ``val/score`` (see ``egofusion.constants``), and
the test-stage collection of per-sequence relative predictions, which the evaluation runner
integrates into trajectories.

Checkpoints carry everything needed to rebuild the inputs without a training sequence:
``checkpoint["egofusion"]`` holds the resolved config, the input metadata of the data module
(normalisation statistics, preprocessing, modalities, window, crop size) and the per-epoch
validation history; a full training state (``last.ckpt``) also the process's random streams
(:mod:`egofusion.training.random_state`), which a resumed ``fit`` continues.
"""

from __future__ import annotations

import logging
import math
from collections import Counter, defaultdict
from collections.abc import Callable, Mapping
from typing import Any

import lightning.pytorch as pl
import numpy as np
import torch
from torch import nn
from torchmetrics import MeanMetric

from egofusion.constants import val_score
from egofusion.models.fusion import PoseOutput
from egofusion.models.loss import PoseLoss, late_fusion_loss
from egofusion.training import random_state

log = logging.getLogger("egofusion")

__all__ = [
    "EgomotionModule",
    "NonFiniteLossError",
    "CHECKPOINT_KEY",
    "pose_errors",
    "window_pair_counts",
]

# The egofusion block of every checkpoint (see the module docstring).
CHECKPOINT_KEY = "egofusion"
CHECKPOINT_VERSION = 1


def pose_errors(pred: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-pair 3-DoF relative pose errors: translation (m) and rotation (deg).

    ``pred`` and ``target`` are ``(..., 3)`` relative poses (dx, dz, dyaw) in frame t. For
    planar poses the KITTI RPE over one frame, ``inv(T_gt) @ T_pred``, has translation norm
    ``||p_xz - t_xz||`` and rotation ``|wrap(p_yaw - t_yaw)|``, so these are exactly the
    per-pair terms of ``metrics.odometry``'s RPE at a step of one frame.
    """
    pred = pred.detach().float().reshape(-1, 3)
    target = target.detach().float().reshape(-1, 3)
    trans = torch.linalg.vector_norm(pred[:, :2] - target[:, :2], dim=1)
    dyaw = torch.remainder(pred[:, 2] - target[:, 2] + math.pi, 2 * math.pi) - math.pi
    return trans, torch.rad2deg(dyaw.abs())


def window_pair_counts(dataset: Any) -> dict[tuple[str, int], int] | None:
    """How many items of a window dataset (``SequenceWindowDataset``: ``windows`` of positions
    into ``frame_dataset.indices``) hold each frame pair ``(sequence, frame)``; None for a
    dataset of single pairs.

    Validation windows start at every pair (stride 1) and test windows may overlap at a run's
    end, so a pair sits in up to T windows; weighting each of its errors by ``1 / count``
    counts every validation pair exactly once in ``val/rpe_*`` and ``val/score``.
    """
    windows = getattr(dataset, "windows", None)
    indices = getattr(getattr(dataset, "frame_dataset", None), "indices", None)
    if windows is None or indices is None:
        return None
    return dict(Counter((str(indices[k][0]), int(indices[k][1])) for w in windows for k in w))


class NonFiniteLossError(FloatingPointError):
    """Raised when the training loss becomes NaN or inf; train.py turns it into a clear stop."""


class _EpochTerms:
    """Batch-size weighted epoch means of one stage's loss terms (all but ``loss``), summed on
    the device step by step and logged once at the epoch's end: a Lightning ``self.log`` call
    costs about half a millisecond a step on a CPU (``benchmarks/bench_lightning_overhead.py``),
    and the pose loss has five terms. Across DDP ranks the sums and weights are added before
    dividing, as Lightning's own ``on_epoch`` means are."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.names: tuple[str, ...] = ()
        self.sums: torch.Tensor | None = None
        self.weight = 0.0

    def update(self, parts: Mapping[str, torch.Tensor], batch_size: int) -> None:
        names = tuple(n for n in parts if n != "loss")
        if not names:
            return
        values = torch.stack([parts[n].detach().float() for n in names]) * batch_size
        if self.sums is None:
            self.names, self.sums = names, values
        elif names != self.names:
            raise RuntimeError(f"loss terms changed within an epoch: {self.names} -> {names}")
        else:
            self.sums += values
        self.weight += batch_size

    def means(self, reduce_sum: Callable[[torch.Tensor], torch.Tensor]) -> dict[str, float]:
        """``{term: epoch mean}`` ({} before any update); ``reduce_sum`` adds a tensor over the
        ranks (the strategy's ``reduce(..., reduce_op="sum")``; the identity in one process)."""
        if self.sums is None:
            return {}
        totals = reduce_sum(torch.cat([self.sums, self.sums.new_tensor([self.weight])]))
        return dict(zip(self.names, (totals[:-1] / totals[-1]).tolist(), strict=True))


class EgomotionModule(pl.LightningModule):
    """Trains and evaluates an egomotion network on 3-DoF relative poses.

    Args:
        model: a fusion network; ``model(batch) -> PoseOutput`` with ``pose`` (B, 3) or, for
            sequence models, (B, T, 3).
        loss: the pose loss (eq. 3.1).
        optimizer: a factory ``optimizer(params) -> torch.optim.Optimizer`` (Hydra partial).
        scheduler: a factory ``scheduler(optimizer) -> ReduceLROnPlateau`` or None.
        aux_loss_weight: weight of each branch's own loss when the model returns branch poses
            (late fusion).
        channels_last: convert 4-D image inputs to channels_last memory format.
        compile: run the network through ``torch.compile`` (``compile=true``).
        config: the resolved run configuration, stored in every checkpoint.
        scale_outputs: map the network's raw outputs through the training targets' mean and
            standard deviation (``pose = mean + std * raw``). The heads then regress
            standardised targets: yaw steps (~0.01 rad) and forward steps (~1 m) differ by two
            orders of magnitude, and without the scaling a freshly initialised head predicts
            yaw noise of ~0.5 rad that takes many epochs to shrink. The loss (eq. 3.1) is still
            computed on physical units. The statistics are buffers, so checkpoints carry them.
    """

    def __init__(
        self,
        model: nn.Module,
        loss: PoseLoss,
        optimizer: Callable[..., torch.optim.Optimizer],
        scheduler: Callable[..., Any] | None = None,
        aux_loss_weight: float = 0.0,
        channels_last: bool = False,
        config: Mapping[str, Any] | None = None,
        scale_outputs: bool = True,
        compile: bool = False,
    ) -> None:
        super().__init__()
        self.scale_outputs = scale_outputs
        self.register_buffer("target_mean", torch.zeros(3))
        self.register_buffer("target_std", torch.ones(3))
        self.model = model
        self.loss = loss
        self.optimizer_factory = optimizer
        self.scheduler_factory = scheduler
        self.aux_loss_weight = float(aux_loss_weight)
        self.channels_last = channels_last
        self.config = dict(config) if config is not None else {}
        self._test_predictions: dict[str, dict[int, np.ndarray]] = defaultdict(dict)
        self._scheduler = None
        self._pending_scheduler_state: dict[str, Any] | None = None
        # The random streams of the checkpoint fit resumes from, set when training starts.
        self._pending_random_state: dict[str, Any] | None = None
        # Validation accumulators (synchronised across DDP ranks by torchmetrics).
        self.val_loss_mean = MeanMetric()
        self.val_rpe_trans = MeanMetric()
        self.val_rpe_rot = MeanMetric()
        # The loss terms' epoch means, logged at each epoch's end (_EpochTerms).
        self._terms = {"train": _EpochTerms(), "val": _EpochTerms()}
        # Window models: (sequence, frame) -> windows of the validation set holding that pair.
        self._val_pair_counts: dict[tuple[str, int], int] | None = None
        # One entry per validation epoch: {"epoch", "loss", "rpe_trans", "rpe_rot", "score"}.
        self.val_history: list[dict[str, float]] = []
        # What the data module says a checkpoint must carry to rebuild the inputs.
        self.input_metadata: dict[str, Any] = {}
        if channels_last:
            self.model = self.model.to(memory_format=torch.channels_last)
        # torch.compile'd view of the network, kept out of the module tree so that checkpoints
        # keep the plain parameter names (loadable with or without compile).
        self.__dict__["_network"] = torch.compile(self.model) if compile else self.model

    # ------------------------------------------------------------------ forward and loss
    def forward(self, batch: Mapping[str, torch.Tensor]) -> PoseOutput:
        if self.channels_last:
            batch = {
                k: v.contiguous(memory_format=torch.channels_last)
                if isinstance(v, torch.Tensor) and v.dim() == 4
                else v
                for k, v in batch.items()
            }
        out = self.__dict__["_network"](batch)
        if not self.scale_outputs:
            return out
        scale = lambda p: self.target_mean + self.target_std * p  # noqa: E731
        return out._replace(
            pose=scale(out.pose),
            branch_poses=None
            if out.branch_poses is None
            else {k: scale(v) for k, v in out.branch_poses.items()},
        )

    def set_target_statistics(self, mean, std) -> None:
        """Set the output scaling from the training targets' ``(3,)`` mean and std."""
        std = torch.as_tensor(std, dtype=torch.float32).clamp_min(1e-6)
        self.target_mean.copy_(torch.as_tensor(mean, dtype=torch.float32))
        self.target_std.copy_(std)

    def setup(self, stage: str) -> None:
        dm = getattr(self.trainer, "datamodule", None) if self._trainer is not None else None
        if stage == "fit" and self.scale_outputs and dm is not None:
            # A resumed run restores the same buffers from its checkpoint afterwards.
            self.set_target_statistics(dm.train_target_mean, dm.train_target_std)
        if stage == "fit" and dm is not None and hasattr(dm, "checkpoint_metadata"):
            self.input_metadata = dict(dm.checkpoint_metadata())
        if stage == "fit" and dm is not None:
            self._set_example_input(dm)
        if stage == "fit":
            self._warn_if_precision_is_emulated()

    def _warn_if_precision_is_emulated(self) -> None:
        """bf16 on a CPU without native bf16: say how much slower it will be, measured."""
        from lightning.pytorch.accelerators import CPUAccelerator

        from egofusion.training.precision import emulated_bf16_warning

        trainer = self.trainer
        if not isinstance(trainer.accelerator, CPUAccelerator) or trainer.global_rank != 0:
            return
        message = emulated_bf16_warning(str(trainer.precision))
        if message:
            logging.getLogger("egofusion").warning(message)

    def _set_example_input(self, dm: Any) -> None:
        """One zero batch of the training inputs' shapes, so the model summary counts FLOPs."""
        from torch.utils.data import default_collate

        try:
            sample = dm.train_dataset[0]
        except (AttributeError, IndexError, TypeError):
            return
        batch = {
            k: torch.zeros_like(v)
            for k, v in default_collate([sample]).items()
            if torch.is_tensor(v) and v.is_floating_point()
        }
        # A tuple: Lightning calls model(*example), and forward takes the batch dict.
        self.example_input_array = (batch,)

    def _losses(self, out: PoseOutput, target: torch.Tensor) -> dict[str, torch.Tensor]:
        if out.branch_poses and self.aux_loss_weight > 0:
            return late_fusion_loss(out, target, self.loss, self.aux_loss_weight)
        return self.loss(out.pose, target)

    def _shared_step(self, batch: Mapping[str, Any], stage: str) -> torch.Tensor:
        out = self(batch)
        parts = self._losses(out, batch["target"])
        loss = parts["loss"]
        if not torch.isfinite(loss):
            raise NonFiniteLossError(
                f"{stage} loss became {loss.item()} at epoch {self.current_epoch}, step "
                f"{self.global_step}. Lower optimizer.lr, check the inputs for NaNs, or set "
                "trainer.gradient_clip_val."
            )
        batch_size = batch["target"].shape[0]
        if stage == "val":
            # val/score is computed on the final pose output only: no loss weight, auxiliary
            # term or fusion stage enters it (egofusion.constants.val_score).
            # Window models: each pair once (weights 1 / windows holding it). val/loss stays
            # the mean over windows, as training's loss.
            trans, rot = pose_errors(out.pose, batch["target"])
            weight = self._val_pair_weights(batch, out.pose)
            self.val_loss_mean.update(loss.detach(), weight=batch_size)
            self.val_rpe_trans.update(trans, weight=weight)
            self.val_rpe_rot.update(rot, weight=weight)
        on_step = stage == "train"
        self.log(
            f"{stage}/loss",
            loss,
            on_step=on_step,
            on_epoch=True,
            prog_bar=True,
            batch_size=batch_size,
            # Epoch values averaged over DDP ranks (a no-op in one process); steps stay local.
            sync_dist=not on_step,
        )
        self._terms[stage].update(parts, batch_size)
        return loss

    def _log_terms(self, stage: str) -> None:
        """``<stage>/loss_<term>``: the epoch means of the loss terms (see ``_EpochTerms``)."""
        means = self._terms[stage].means(lambda t: self.trainer.strategy.reduce(t, reduce_op="sum"))
        for name, value in means.items():
            self.log(f"{stage}/loss_{name}", value, on_epoch=True)
        self._terms[stage].reset()

    # ------------------------------------------------------------------ Lightning hooks
    def training_step(self, batch: Mapping[str, Any], batch_idx: int) -> torch.Tensor:
        return self._shared_step(batch, "train")

    def validation_step(self, batch: Mapping[str, Any], batch_idx: int) -> torch.Tensor:
        return self._shared_step(batch, "val")

    def on_train_epoch_start(self) -> None:
        self._terms["train"].reset()

    def on_train_epoch_end(self) -> None:
        opt = self.optimizers(use_pl_optimizer=False)
        self.log("train/lr", opt.param_groups[0]["lr"], on_epoch=True)
        self._log_terms("train")

    def on_test_epoch_start(self) -> None:
        self._test_predictions = defaultdict(dict)

    def test_step(self, batch: Mapping[str, Any], batch_idx: int) -> None:
        out = self(batch)
        pose = out.pose.detach().float().cpu().numpy()
        frames = np.asarray(
            batch["frame"].cpu() if torch.is_tensor(batch["frame"]) else batch["frame"]
        )
        sequences = batch["sequence"]
        # Window model: (B, T, 3), "frame" is the window's first frame. A pair in two windows
        # (the last one of a sequence overlaps) keeps the later window's prediction, so every
        # test pair has one.
        if pose.ndim == 3:
            for b in range(pose.shape[0]):
                for k in range(pose.shape[1]):
                    self._test_predictions[sequences[b]][int(frames[b]) + k] = pose[b, k]
        else:
            for b in range(pose.shape[0]):
                self._test_predictions[sequences[b]][int(frames[b])] = pose[b]

    def test_predictions(self) -> dict[str, np.ndarray]:
        """Relative 3-DoF predictions per test sequence, ``(N-1, 3)`` in frame order."""
        out = {}
        for seq, by_frame in self._test_predictions.items():
            frames = sorted(by_frame)
            expected = list(range(len(frames)))
            if frames != expected:
                missing = sorted(set(range(max(frames) + 1)) - set(frames))[:5]
                raise RuntimeError(f"test predictions for sequence {seq} skip frames {missing}")
            out[seq] = np.stack([by_frame[f] for f in frames]).astype(np.float64)
        return dict(sorted(out.items()))

    # ------------------------------------------------------------------ optimisation
    def configure_optimizers(self):
        optimizer = self.optimizer_factory(params=self.parameters())
        # The plateau scheduler is stepped here, at the end of each validation epoch, rather
        # than by Lightning: Lightning steps epoch schedulers after the checkpoint of that epoch
        # is written, so a resumed run would silently miss one scheduler step.
        self._scheduler = None
        if self.scheduler_factory is not None:
            self._scheduler = self.scheduler_factory(optimizer=optimizer)
            if self._pending_scheduler_state is not None:
                self._scheduler.load_state_dict(self._pending_scheduler_state)
                self._pending_scheduler_state = None
        return optimizer

    def on_validation_epoch_start(self) -> None:
        for metric in (self.val_loss_mean, self.val_rpe_trans, self.val_rpe_rot):
            metric.reset()
        self._terms["val"].reset()
        loaders = self.trainer.val_dataloaders
        loader = loaders[0] if isinstance(loaders, list | tuple) and loaders else loaders
        self._val_pair_counts = window_pair_counts(getattr(loader, "dataset", None))

    def _val_pair_weights(
        self, batch: Mapping[str, Any], pose: torch.Tensor
    ) -> torch.Tensor | float:
        """``(B*T,)`` weights ``1 / windows holding the pair`` for a window model's
        validation batch (``"frame"`` is each window's first frame); 1.0 for pair models."""
        if pose.ndim != 3 or not self._val_pair_counts:
            return 1.0
        counts = self._val_pair_counts
        frames = batch["frame"].tolist() if torch.is_tensor(batch["frame"]) else batch["frame"]
        B, T = pose.shape[:2]
        weights = [
            1.0 / counts.get((str(batch["sequence"][b]), int(frames[b]) + k), 1)
            for b in range(B)
            for k in range(T)
        ]
        return torch.tensor(weights, dtype=torch.float32, device=pose.device)

    def on_validation_epoch_end(self) -> None:
        if self.trainer.sanity_checking or self.val_rpe_trans.update_count == 0:
            return
        self._log_terms("val")
        val_loss = float(self.val_loss_mean.compute())
        rpe_trans = float(self.val_rpe_trans.compute())
        rpe_rot = float(self.val_rpe_rot.compute())
        score = val_score(rpe_trans, rpe_rot)
        self.log("val/rpe_trans", rpe_trans, prog_bar=False)
        self.log("val/rpe_rot", rpe_rot, prog_bar=False)
        self.log("val/score", score, prog_bar=True)
        self.val_history = [h for h in self.val_history if h["epoch"] != self.current_epoch]
        self.val_history.append(
            {
                "epoch": int(self.current_epoch),
                "loss": val_loss,
                "rpe_trans": rpe_trans,
                "rpe_rot": rpe_rot,
                "score": score,
            }
        )
        if self._scheduler is not None:
            self._scheduler.step(val_loss)

    def best_validation(self, key: str = "score") -> dict[str, float] | None:
        """The validation epoch with the lowest ``key`` (``score`` or ``loss``), or None."""
        finite = [h for h in self.val_history if math.isfinite(h.get(key, math.nan))]
        return min(finite, key=lambda h: h[key]) if finite else None

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        checkpoint[CHECKPOINT_KEY] = {
            "version": CHECKPOINT_VERSION,
            "config": self.config,
            "inputs": self.input_metadata,
            "val_history": list(self.val_history),
        }
        if "optimizer_states" in checkpoint:  # a full state (last.ckpt), not best.ckpt's weights
            checkpoint[CHECKPOINT_KEY]["random_state"] = random_state.capture()
        # Kept for checkpoints read by older egofusion versions.
        checkpoint["egofusion_config"] = self.config
        if getattr(self, "_scheduler", None) is not None:
            checkpoint["egofusion_scheduler"] = self._scheduler.state_dict()

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        block = checkpoint.get(CHECKPOINT_KEY) or {}
        self.val_history = list(block.get("val_history", []))
        if block.get("inputs"):
            self.input_metadata = dict(block["inputs"])
        state = checkpoint.get("egofusion_scheduler")
        if state is not None and getattr(self, "_scheduler", None) is not None:
            self._scheduler.load_state_dict(state)
        else:
            self._pending_scheduler_state = state
        self._pending_random_state = None
        if checkpoint.get("optimizer_states") is not None and self._fitting():
            self._pending_random_state = block.get("random_state")
            if self._pending_random_state is None:
                log.warning(
                    "resume: the checkpoint holds no random state (written by an older "
                    "egofusion); augmentation and dropout restart their random streams from "
                    "seed=%s, so this run will not equal an uninterrupted one",
                    self.config.get("seed"),
                )

    def _fitting(self) -> bool:
        from lightning.pytorch.trainer.states import TrainerFn

        trainer = self._trainer
        return trainer is not None and trainer.state.fn == TrainerFn.FITTING

    def on_train_start(self) -> None:
        # The last hook before the first training batch is drawn (Lightning has built the
        # loader by now; nothing between here and that batch draws): the resumed run's streams
        # continue where the checkpoint's run left them.
        if self._pending_random_state is not None:
            skipped = random_state.restore(self._pending_random_state)
            self._pending_random_state = None
            if skipped:
                log.warning("resume: random streams not restored: %s", "; ".join(skipped))
