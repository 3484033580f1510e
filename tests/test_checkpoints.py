"""Checkpoints: atomic writes, clear load errors, best tracking across a resume, and refusing a
checkpoint of another model (training/checkpoint.py, pipeline.find_last_checkpoint)."""

from __future__ import annotations

import os

import pytest
import torch

from egofusion.training.checkpoint import (
    AtomicCheckpointIO,
    BestCheckpoint,
    CheckpointError,
    incompatibilities,
    load_checkpoint,
)


def _config(encoder: str = "resnet18") -> dict:
    return {
        "encoder": {"name": encoder, "pretrained": False},
        "fusion": {"_target_": "egofusion.models.fusion.IntermediateFusion", "grouping": "paper"},
        "data": {"modalities": ["rgb", "flow", "depth"], "window": 1, "pair_rgb": False},
    }


def _ckpt(config: dict) -> dict:
    return {"state_dict": {"w": torch.zeros(2)}, "egofusion": {"version": 1, "config": config}}


def test_a_write_killed_midway_keeps_the_previous_checkpoint(tmp_path, monkeypatch):
    io = AtomicCheckpointIO()
    path = tmp_path / "checkpoints" / "last.ckpt"
    io.save_checkpoint(_ckpt(_config()), path)
    good = path.read_bytes()

    def killed(obj, f, *args, **kwargs):
        with open(f, "wb") as fh:
            fh.write(b"\0" * 10)
        raise KeyboardInterrupt  # the process dies while the file is half written

    monkeypatch.setattr(torch, "save", killed)
    with pytest.raises(KeyboardInterrupt):
        io.save_checkpoint(_ckpt(_config()), path)
    assert path.read_bytes() == good
    assert sorted(p.name for p in path.parent.iterdir()) == ["last.ckpt"]


def test_an_empty_checkpoint_names_the_file(tmp_path):
    path = tmp_path / "last.ckpt"
    path.write_bytes(b"")
    with pytest.raises(CheckpointError, match="last.ckpt"):
        load_checkpoint(path)
    with pytest.raises(CheckpointError, match="truncated"):
        AtomicCheckpointIO().load_checkpoint(path)


def test_another_model_is_refused_with_the_differing_keys():
    reasons = incompatibilities(_config("resnet18"), _config("small_cnn"))
    assert len(reasons) == 1 and reasons[0].startswith("encoder:")
    assert "small_cnn" in reasons[0]
    same = _config()
    same["encoder"]["pretrained"] = True  # does not change the parameters
    assert incompatibilities(_config(), same) == []


def test_resume_true_skips_checkpoints_of_another_model(tmp_path, monkeypatch):
    from egofusion.pipeline import find_last_checkpoint

    old = tmp_path / "outputs" / "a" / "checkpoints" / "last.ckpt"
    new = tmp_path / "outputs" / "b" / "checkpoints" / "last.ckpt"
    AtomicCheckpointIO().save_checkpoint(_ckpt(_config("resnet18")), old)
    AtomicCheckpointIO().save_checkpoint(_ckpt(_config("small_cnn")), new)
    os.utime(old, (1, 1))  # `new` is the newest, but holds another encoder
    found = find_last_checkpoint(tmp_path / "outputs", config=_config("resnet18"))
    assert found == old
    assert find_last_checkpoint(tmp_path / "outputs", config=_config("resnet50")) is None


def test_best_tracking_survives_a_resume_into_a_new_folder(tmp_path):
    old_dir, new_dir = tmp_path / "run1" / "checkpoints", tmp_path / "run2" / "checkpoints"
    old_dir.mkdir(parents=True)
    (old_dir / "best.ckpt").write_bytes(b"best weights")
    first = BestCheckpoint(dirpath=old_dir, filename="best", monitor="val/score", mode="min")
    first.best_model_score = torch.tensor(0.25)
    first.best_model_path = str(old_dir / "best.ckpt")
    state = first.state_dict()
    resumed = BestCheckpoint(dirpath=new_dir, filename="best", monitor="val/score", mode="min")
    resumed.load_state_dict(state)
    assert float(resumed.best_model_score) == pytest.approx(0.25)
    assert (new_dir / "best.ckpt").read_bytes() == b"best weights"
    assert resumed.best_model_path == str(new_dir / "best.ckpt")
