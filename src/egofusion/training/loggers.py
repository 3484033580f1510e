"""The TensorBoard logger of a run: one TensorBoard run per run folder, epochs on the x axis.

Lightning's ``TensorBoardLogger`` (``conf/logger/tensorboard.yaml`` targets this class) with
three changes, so that TensorBoard's first view shows the losses and the validation metrics:

- Per-epoch series are written at step = epochs completed (1, 2, ...), so every chart of them,
  CUSTOM SCALARS included, has epochs on its x axis. Per-step series (Lightning names them
  ``<tag>_step``) keep the global step.
- Tags are renamed through ``tags``. TIME SERIES sorts groups by name and opens only the first
  two, so the key series live in the groups ``loss`` (``loss/train``, ``loss/val``) and
  ``metrics`` (``metrics/val/score``, ``metrics/val/rpe_trans``, ``metrics/val/rpe_rot``),
  which sort before ``plots``, ``test``, ``train`` and ``val``. The names the training code
  monitors (``val/score`` for checkpoints, early stopping and Optuna) are unchanged: only the
  TensorBoard tags differ.
- Lightning's ``epoch`` scalar (a staircase at every logging step) is dropped: the step of a
  per-epoch series already is its epoch.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from lightning.pytorch.loggers import TensorBoardLogger as _LightningTensorBoardLogger
from lightning.pytorch.utilities import rank_zero_only

__all__ = ["STEP_SUFFIX", "TensorBoardLogger"]

# Lightning's suffix of the per-step half of a metric logged with on_step and on_epoch.
STEP_SUFFIX = "_step"


class TensorBoardLogger(_LightningTensorBoardLogger):
    """Lightning's TensorBoard logger with renamed tags and per-epoch series at step = epoch.

    Args:
        save_dir: the folder whose events form one TensorBoard run; with ``name=""`` and
            ``version=""`` the events go straight into it, so the TensorBoard run is named
            after the run folder (``multirun/<date>/<time>/optimizer=sgd``).
        tags: Lightning metric name -> TensorBoard tag; names not listed keep their name.
        drop: Lightning metric names never written (``epoch``).
        epoch_axis: write per-epoch series at step = epochs completed (else the global step).
        **kwargs: Lightning's ``TensorBoardLogger`` arguments (``name``, ``version``, ...).
    """

    def __init__(
        self,
        save_dir: str,
        name: str | None = "",
        version: int | str | None = "",
        tags: Mapping[str, str] | None = None,
        drop: Sequence[str] = ("epoch",),
        epoch_axis: bool = True,
        **kwargs: Any,
    ) -> None:
        kwargs.setdefault("default_hp_metric", False)
        super().__init__(save_dir, name=name, version=version, **kwargs)
        self.tags = dict(tags or {})
        self.drop = frozenset(drop)
        self.epoch_axis = bool(epoch_axis)

    def tag(self, name: str) -> str:
        """The TensorBoard tag of a Lightning metric name."""
        return self.tags.get(name, name)

    @rank_zero_only
    def log_metrics(self, metrics: Mapping[str, Any], step: int | None = None) -> None:
        # Lightning adds the 0-based ``epoch`` to every dict it logs during fit.
        epoch = metrics.get("epoch")
        per_step: dict[str, Any] = {}
        per_epoch: dict[str, Any] = {}
        for name, value in metrics.items():
            if name in self.drop:
                continue
            target = per_step if name.endswith(STEP_SUFFIX) else per_epoch
            target[self.tag(name)] = value
        if per_step:
            super().log_metrics(per_step, step)
        if per_epoch:
            use_epoch = self.epoch_axis and epoch is not None
            super().log_metrics(per_epoch, int(epoch) + 1 if use_epoch else step)

    @rank_zero_only
    def save(self) -> None:
        # No hparams.yaml: the run folder holds config_resolved.yaml, and the HPARAMS row is
        # written by egofusion.pipeline.log_hparams.
        self.experiment.flush()
