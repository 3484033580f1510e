"""A modality added without editing ``src/``: tests/plugins/toy_modality.py declares an image
and a sequence modality, the config imports it (``data.modality_plugins``), and the real train
app trains on both at the tiny preset; the checkpoint carries their statistics."""

from __future__ import annotations

import json

import pytest

pytestmark = pytest.mark.e2e

PLUGIN = "tests.plugins.toy_modality"


def test_a_plugin_modality_trains_end_to_end(tiny_cache_dir, tmp_path, tiny_overrides, run_train):
    import torch

    run_dir = tmp_path / "run"
    run_train(
        [
            *tiny_overrides(tiny_cache_dir, run_dir),
            f"data.modality_plugins=[{PLUGIN}]",
            "data.modalities=[toy_gray,toy_profile]",
            "encoder=test_tiny",
            "evaluation.baselines=[mean_motion]",
        ],
        cwd=tmp_path,
    )
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert {"09", "10"} <= set(metrics["fusion"])
    assert metrics["fusion"]["09"]["rpe_trans"] > 0
    ckpt = torch.load(run_dir / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    inputs = ckpt["egofusion"]["inputs"]
    assert inputs["modalities"] == ["toy_gray", "toy_profile"]
    assert inputs["modality_plugins"] == [PLUGIN]
    assert set(inputs["norm_stats"]["extra"]) == {"toy_gray"}  # toy_profile has no statistics
    assert list(inputs["prep"]["extra"]) == ["toy_gray", "toy_profile"]
    state = ckpt["state_dict"]
    # One 2-D CNN branch for the image, one 1-D CNN branch for the sequence.
    assert any(k.startswith("model.encoders.toy_gray.blocks") for k in state)
    conv1d = [v for k, v in state.items() if k.startswith("model.encoders.toy_profile.blocks.0")]
    assert conv1d and conv1d[0].ndim == 3  # Conv1d weight (out, in, k)

    # eval.py rebuilds the network and the inputs from the checkpoint, the plugin named again.
    eval_dir = tmp_path / "eval"
    run_train(
        [
            f"ckpt_path={run_dir / 'checkpoints' / 'best.ckpt'}",  # what the run tested
            f"data.modality_plugins=[{PLUGIN}]",
            "data.preset=tiny",
            "data.num_workers=0",
            f"data.cache_dir={tiny_cache_dir}",
            f"hydra.run.dir={eval_dir}",
            "evaluation.baselines=[mean_motion]",
        ],
        cwd=tmp_path,
        script="eval.py",
    )
    again = json.loads((eval_dir / "metrics.json").read_text())
    assert again["fusion"]["09"]["rpe_trans"] == pytest.approx(metrics["fusion"]["09"]["rpe_trans"])


def test_an_unknown_modality_names_the_plugin_setting(
    tiny_cache_dir, tmp_path, tiny_overrides, compose, monkeypatch
):
    from egofusion.train import train

    monkeypatch.chdir(tmp_path)
    cfg = compose(
        [o for o in tiny_overrides(tiny_cache_dir, tmp_path) if "hydra." not in o]
        + ["data.modalities=[toy_gray]"],
        output_dir=tmp_path,
    )
    with pytest.raises(Exception, match="data.modality_plugins"):
        train(cfg)
