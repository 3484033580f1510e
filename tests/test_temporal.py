"""Temporal context (``temporal=gru|transformer``, models/temporal.py).

Unit tier: shapes over the early and intermediate stages, the untrained wrapper equal to its
stage pair by pair, causality, refusals (late fusion, DeepVO, a window of one). Config tier:
the temporal group's composition, validation metrics that count each pair once however many
windows hold it, and a tiny training run per kind whose test stage predicts every test pair
exactly once (and whose metrics are those pairs' errors).
"""

from __future__ import annotations

import math
from collections import Counter
from functools import partial
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from egofusion.models.encoders import build_encoder
from egofusion.models.fusion import EarlyFusion, IntermediateFusion, LateFusion
from egofusion.models.heads import PerDofHeads
from egofusion.models.temporal import TemporalFusion, sinusoidal_positions

ALL = ["rgb", "flow", "depth"]
TINY_ENCODER = partial(build_encoder, "test_tiny")
KINDS = ("gru", "transformer")


def _window_batch(B: int = 2, T: int = 3, H: int = 16, W: int = 32, seed: int = 0) -> dict:
    g = torch.Generator().manual_seed(seed)
    return {
        "rgb": torch.randn(B, T, 3, H, W, generator=g),
        "flow": torch.randn(B, T, 2, H, W, generator=g),
        "depth": torch.randn(B, T, 1, H, W, generator=g),
        "target": torch.randn(B, T, 3, generator=g),
    }


def _stage(cls):
    return cls(ALL, TINY_ENCODER, PerDofHeads)


def _wrapped(cls, kind: str, causal: bool = False) -> TemporalFusion:
    torch.manual_seed(0)
    return TemporalFusion(_stage(cls), kind=kind, window=3, hidden=32, heads=4, causal=causal)


# --------------------------------------------------------------------------- unit tier
@pytest.mark.parametrize("cls", [IntermediateFusion, EarlyFusion], ids=["intermediate", "early"])
@pytest.mark.parametrize("kind", KINDS)
def test_every_pair_of_the_window_gets_a_pose(cls, kind):
    model = _wrapped(cls, kind)
    batch = _window_batch()
    out = model(batch)
    assert out.pose.shape == (2, 3, 3) and torch.isfinite(out.pose).all()
    assert model.window == 3 and model.modalities == ("rgb", "flow", "depth")
    # Untrained (zero output projection), the wrapper is its stage, pair by pair.
    model.eval()
    folded = {k: v.flatten(0, 1) for k, v in batch.items()}
    with torch.no_grad():
        per_pair = model.stage(folded).pose.reshape(2, 3, 3)
        torch.testing.assert_close(model(batch).pose, per_pair)
    # Backward reaches the encoders and, through the output projection, the temporal layers.
    model.train()
    model(batch).pose.square().sum().backward()
    assert model.out_proj.weight.grad.abs().sum() > 0
    assert all(p.grad is not None for p in model.stage.parameters() if p.requires_grad)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("causal", [False, True], ids=["whole-window", "causal"])
def test_a_pair_sees_later_pairs_only_when_not_causal(kind, causal):
    model = _wrapped(IntermediateFusion, kind, causal=causal).eval()
    nn.init.normal_(model.out_proj.weight, std=0.5)  # as after training: context matters
    batch = _window_batch()
    later = {k: v.clone() for k, v in batch.items()}
    later["rgb"][:, -1] += 1.0  # change the window's last pair only
    with torch.no_grad():
        a, b = model(batch).pose, model(later).pose
    earlier_moved = (a[:, :-1] - b[:, :-1]).abs().max().item()
    assert (a[:, -1] - b[:, -1]).abs().max() > 1e-4  # the pair itself always moves
    if causal:
        assert earlier_moved < 1e-6
    else:
        assert earlier_moved > 1e-4


def test_sinusoidal_positions_are_distinct_and_bounded():
    pe = sinusoidal_positions(7, 33)
    assert pe.shape == (7, 33) and pe.abs().max() <= 1.0
    assert torch.cdist(pe, pe).fill_diagonal_(1.0).min() > 0.1


def test_late_fusion_and_deepvo_are_refused():
    from egofusion.models.deepvo import DeepVO

    with pytest.raises(ValueError, match="fusion=late") as err:
        TemporalFusion(_stage(LateFusion), kind="gru", window=3)
    assert "fusion=intermediate or fusion=early" in str(err.value)
    deepvo = DeepVO(window=3, lstm_hidden=8, width=0.1)
    with pytest.raises(ValueError, match="fusion=deepvo") as err:
        TemporalFusion(deepvo, kind="transformer", window=3)
    assert "temporal=none" in str(err.value)
    with pytest.raises(ValueError, match="data.window=1"):
        TemporalFusion(_stage(IntermediateFusion), kind="gru", window=1)
    with pytest.raises(ValueError, match="choose from"):
        TemporalFusion(_stage(IntermediateFusion), kind="lstm", window=3)


def test_a_batch_of_single_pairs_is_refused_with_the_window_named():
    model = _wrapped(IntermediateFusion, "gru")
    pairs = {k: v[:, 0] for k, v in _window_batch().items()}  # (B, C, H, W): no T
    with pytest.raises(ValueError, match=r"data.window > 1"):
        model(pairs)


# --------------------------------------------------------------------------- config tier
def _tiny(tiny_overrides, cache_dir: Path, run_dir: Path, *extra: str) -> list[str]:
    base = [o for o in tiny_overrides(cache_dir, run_dir) if not o.startswith("hydra.")]
    return [*base, "encoder=test_tiny", "evaluation.baselines=[mean_motion]", *extra]


@pytest.mark.e2e
def test_the_temporal_group_composes(compose, tmp_path):
    from egofusion.pipeline import build_network

    none = compose([], output_dir=tmp_path)
    assert "temporal" not in none.fusion and none.data.window == 1  # the per-pair model, as before
    gru = compose(["temporal=gru", "encoder=test_tiny"], output_dir=tmp_path)
    assert gru.data.window == 5 and gru.fusion.temporal.window == 5
    net = build_network(gru)
    assert isinstance(net, TemporalFusion) and net.kind == "gru" and net.window == 5
    assert isinstance(net.stage, IntermediateFusion)
    early = compose(
        ["temporal=transformer", "fusion=early", "data.window=3", "encoder=test_tiny"],
        output_dir=tmp_path,
    )
    net = build_network(early)
    assert net.kind == "transformer" and net.window == 3 and isinstance(net.stage, EarlyFusion)
    small_deepvo = ["fusion.lstm_hidden=8", "fusion.width=0.1"]
    for fusion, named, extra in (
        ("late", "fusion=late", []),
        ("deepvo", "fusion=deepvo", small_deepvo),
    ):
        cfg = compose(
            [f"fusion={fusion}", "temporal=gru", "encoder=test_tiny", *extra], output_dir=tmp_path
        )
        with pytest.raises(ValueError, match=named):
            build_network(cfg)


class _OffsetNet(nn.Module):
    """pose = target + (0.001 * frame**2, 0, 0) per pair: a known error per pair, not linear
    in the frame (a linear one averages the same under both rules on symmetric coverage)."""

    window = 3

    def __init__(self) -> None:
        super().__init__()
        self.unused = nn.Parameter(torch.zeros(()))

    def forward(self, batch):
        from egofusion.models.fusion import PoseOutput

        target = batch["target"]  # (B, T, 3)
        frames = batch["frame"][:, None] + torch.arange(target.shape[1])  # (B, T)
        offset = torch.zeros_like(target)
        offset[..., 0] = 0.001 * frames.float() ** 2
        return PoseOutput(pose=target + offset + 0 * self.unused)


@pytest.mark.e2e
def test_validation_counts_each_pair_once(tiny_cache_dir, tmp_path, tiny_overrides, compose):
    """Validation windows are consecutive, plus one ending at each block's end, so a pair near
    the end sits in two of them; val/rpe_trans is the mean over distinct pairs, not over
    (window, position)."""
    import lightning.pytorch as pl

    from egofusion.pipeline import build_datamodule, build_module
    from egofusion.training.module import window_pair_counts

    cfg = compose(
        _tiny(
            tiny_overrides,
            tiny_cache_dir,
            tmp_path,
            "temporal=gru",
            "data.window=3",
            # One validation block of about half a sequence: longer than a window and not a
            # multiple of it, so its last window overlaps the one before.
            "data.val_fraction=0.5",
            "data.val_blocks=1",
        ),
        output_dir=tmp_path,
    )
    dm = build_datamodule(cfg)
    dm.setup("fit")
    counts = window_pair_counts(dm.val_dataset)
    assert counts and max(counts.values()) > 1  # overlapping windows: the case under test
    distinct = float(np.mean([0.001 * t**2 for _, t in counts]))
    per_window_position = float(
        np.mean([0.001 * t**2 for (_, t), c in counts.items() for _ in range(c)])
    )
    assert per_window_position != pytest.approx(distinct, rel=5e-3)  # the rules differ here
    module = build_module(cfg, network=_OffsetNet())
    trainer = pl.Trainer(
        logger=False, enable_progress_bar=False, enable_checkpointing=False, accelerator="cpu"
    )
    (logged,) = trainer.validate(module, datamodule=dm, verbose=False)
    assert logged["val/rpe_trans"] == pytest.approx(distinct, rel=1e-5)
    assert logged["val/rpe_rot"] == pytest.approx(0.0, abs=1e-6)
    assert window_pair_counts(dm.val_dataset.frame_dataset) is None  # a pair dataset: no weights


@pytest.fixture
def test_writes(monkeypatch):
    """Every (sequence, frame) the test stage writes a prediction for, with multiplicity, and
    the per-sequence predictions the evaluation then reads."""
    from egofusion.training.module import EgomotionModule

    writes: Counter = Counter()
    last: dict = {}  # (sequence, frame) -> the latest window's prediction of that pair
    read: dict = {}
    test_step, predictions = EgomotionModule.test_step, EgomotionModule.test_predictions

    def counting_step(self, batch, batch_idx):
        pose = self(batch).pose.detach().float().numpy()  # (B, T, 3), eval mode: deterministic
        for b, (s, f) in enumerate(zip(batch["sequence"], batch["frame"].tolist(), strict=True)):
            for k in range(pose.shape[1]):
                writes[(s, f + k)] += 1
                last[(s, f + k)] = pose[b, k]
        return test_step(self, batch, batch_idx)

    def reading(self):
        read.update(predictions(self))
        return dict(read)

    monkeypatch.setattr(EgomotionModule, "test_step", counting_step)
    monkeypatch.setattr(EgomotionModule, "test_predictions", reading)
    return writes, last, read


@pytest.mark.e2e
@pytest.mark.parametrize(
    "kind, window",
    [("gru", 2), pytest.param("transformer", 3, marks=pytest.mark.slow)],
)
def test_tiny_training_predicts_every_test_pair_once(
    kind, window, tiny_cache_dir, tiny_world, tmp_path, tiny_overrides, compose, test_writes
):
    import json

    from egofusion.data.kitti import open_sequence
    from egofusion.geometry import relative_targets
    from egofusion.train import train
    from egofusion.training.module import pose_errors

    cfg = compose(
        _tiny(
            tiny_overrides, tiny_cache_dir, tmp_path, f"temporal={kind}", f"data.window={window}"
        ),
        output_dir=tmp_path,
    )
    assert math.isfinite(train(cfg))
    writes, last, read = test_writes
    metrics = json.loads((tmp_path / "metrics.json").read_text())["fusion"]
    for seq in ("09", "10"):
        sequence = open_sequence(tiny_world, seq)
        n_pairs = len(sequence) - 1
        # Test windows tile the pairs; where T does not divide their number (2 over 9 pairs:
        # 0-1, 2-3, 4-5, 6-7, then 7-8) the last window overlaps and its first pair is written
        # twice; the evaluation still reads one prediction per pair.
        written = {f: c for (s, f), c in writes.items() if s == seq}
        assert sorted(written) == list(range(n_pairs)), seq
        overlap = window - n_pairs % window if n_pairs % window else 0
        twice = list(range(n_pairs - window, n_pairs - window + overlap))
        assert [f for f, c in sorted(written.items()) if c > 1] == twice, written
        assert all(c <= 2 for c in written.values())
        assert read[seq].shape == (n_pairs, 3) and np.isfinite(read[seq]).all()
        # An overlapped pair keeps the later window's prediction.
        expected = np.stack([last[(seq, f)] for f in range(n_pairs)])
        np.testing.assert_allclose(read[seq], expected, rtol=1e-5, atol=1e-6)
        rows = np.loadtxt(tmp_path / "predictions" / f"{seq}.txt", ndmin=2)
        assert rows.shape == (n_pairs + 1, 12)
        # The metrics are the mean over those pairs, each once.
        targets = relative_targets(sequence.poses)
        trans, rot = pose_errors(torch.from_numpy(read[seq]), torch.from_numpy(targets))
        assert metrics[seq]["rpe_trans"] == pytest.approx(trans.mean().item(), rel=1e-4)
        assert metrics[seq]["rpe_rot"] == pytest.approx(rot.mean().item(), rel=1e-3)


@pytest.mark.e2e
@pytest.mark.slow
def test_eval_rebuilds_a_temporal_checkpoint(
    tiny_cache_dir, tmp_path, tiny_overrides, compose, run_train
):
    """eval.py rebuilds the wrapper from the checkpoint's fusion node (temporal included), its
    clean pass reproduces the training run's test metrics, and a degraded pass runs."""
    import json

    from egofusion.train import train

    run = tmp_path / "run"
    run.mkdir()
    cfg = compose(
        _tiny(tiny_overrides, tiny_cache_dir, run, "temporal=transformer", "data.window=3"),
        output_dir=run,
    )
    train(cfg)
    out = tmp_path / "eval"
    run_train(
        [
            f"ckpt_path={run / 'checkpoints' / 'best.ckpt'}",
            "data.preset=tiny",
            "data.num_workers=0",
            f"data.cache_dir={tiny_cache_dir}",
            "evaluation.baselines=[mean_motion]",
            "degrade=[noise]",
            f"hydra.run.dir={out}",
        ],
        cwd=tmp_path,
        script="eval.py",
    )
    resolved = (out / "config_resolved.yaml").read_text()
    assert "egofusion.models.temporal.TemporalFusion" in resolved and "window: 3" in resolved
    trained = json.loads((run / "metrics.json").read_text())["fusion"]
    evaluated = json.loads((out / "metrics.json").read_text())["fusion"]
    for seq in ("09", "10"):
        assert evaluated[seq]["rpe_trans"] == pytest.approx(trained[seq]["rpe_trans"], rel=1e-6)
    assert (out / "robustness.json").is_file()


def test_temporal_epochs_see_each_training_pair_once(
    tiny_cache_dir, tmp_path, tiny_overrides, compose
):
    """temporal=gru strides its training windows by data.window (an epoch sees each pair once,
    as temporal=none's does); DeepVO keeps a window at every pair (data.window_stride=null)."""
    from egofusion.pipeline import build_datamodule

    def starts(*extra: str) -> list[int]:
        cfg = compose(_tiny(tiny_overrides, tiny_cache_dir, tmp_path, *extra), output_dir=tmp_path)
        dm = build_datamodule(cfg)
        dm.setup("fit")
        ds = dm.train_dataset
        return [ds.frame_dataset.indices[w[0]] for w in ds.windows], ds.stride

    split = ("data.window=2", "data.val_fraction=0.2", "data.val_blocks=1")
    gru, gru_stride = starts("temporal=gru", *split)
    deepvo, deepvo_stride = starts("fusion=deepvo", *split)
    assert (gru_stride, deepvo_stride) == (2, 1)
    assert set(gru) < set(deepvo) and len(deepvo) >= 2 * len(gru) - 2 * 8  # 8 training seqs
