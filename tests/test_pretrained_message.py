"""``experiment=paper`` (``encoder.pretrained=true``) on a machine without the ImageNet weights
stops at startup with one message: the expected file, ``TORCH_HOME`` and
``encoder.allow_download=true`` (issue 26 item 4). Every test runs under an empty temporary
TORCH_HOME with downloads and sockets refused, so no real weights are found and nothing is
fetched.
"""

from __future__ import annotations

import socket
import time

import pytest
import torch
import torchvision

from egofusion import pipeline
from egofusion.models.encoders import PretrainedWeightsMissing, require_pretrained_weights

RESNET18_FILE = "resnet18-f37072fd.pth"  # basename of ResNet18_Weights.IMAGENET1K_V1.url


@pytest.fixture
def torch_home(tmp_path, monkeypatch):
    """An empty TORCH_HOME; downloads and network connections raise."""

    def refuse(*args, **kwargs):
        raise AssertionError("network access attempted")

    home = tmp_path / "torch_home"
    monkeypatch.setenv("TORCH_HOME", str(home))
    monkeypatch.setattr(torch.hub, "_hub_dir", None, raising=False)  # no earlier set_dir
    monkeypatch.setattr(torch.hub, "load_state_dict_from_url", refuse)
    monkeypatch.setattr(torchvision.models._api, "load_state_dict_from_url", refuse)
    monkeypatch.setattr(socket.socket, "connect", refuse)
    return home


def _assert_message(msg: str, home, arch: str = "resnet18", file: str = RESNET18_FILE) -> None:
    expected = home / "hub" / "checkpoints" / file
    assert f"expected file: {expected}" in msg
    assert f"TORCH_HOME={home}" in msg
    assert "encoder.allow_download=true" in msg
    assert "encoder.pretrained=false" in msg
    assert f"torchvision.models.{arch}(weights='IMAGENET1K_V1')" in msg


def test_missing_weights_message(torch_home):
    with pytest.raises(PretrainedWeightsMissing) as info:
        require_pretrained_weights("resnet18")
    _assert_message(str(info.value), torch_home)
    assert not (torch_home / "hub").exists()  # nothing created, nothing fetched


def test_allow_download_and_present_file_pass_without_reading(torch_home):
    assert require_pretrained_weights("resnet18", allow_download=True) is None
    path = torch_home / "hub" / "checkpoints" / RESNET18_FILE
    path.parent.mkdir(parents=True)
    path.write_bytes(b"not a checkpoint: the check must not load it")
    assert require_pretrained_weights("resnet18") == path
    assert require_pretrained_weights("small_cnn") is None  # no torchvision weights


def test_paper_config_fails_at_validate_config(torch_home, compose, tmp_path):
    cfg = compose(["experiment=paper", f"data.cache_dir={tmp_path / 'cache'}"], output_dir=tmp_path)
    assert cfg.encoder.pretrained and not cfg.encoder.allow_download
    started = time.perf_counter()
    with pytest.raises(PretrainedWeightsMissing) as info:
        pipeline.validate_config(cfg)
    assert time.perf_counter() - started < 5.0
    _assert_message(str(info.value), torch_home)
    assert not (tmp_path / "cache").exists()


@pytest.mark.parametrize("extra", [["encoder.allow_download=true"], ["encoder.pretrained=false"]])
def test_paper_config_ways_out(torch_home, compose, tmp_path, extra):
    cfg = compose(["experiment=paper", *extra], output_dir=tmp_path)
    pipeline.validate_config(cfg)  # no error, no download


def test_branch_encoder_is_checked_too(torch_home, compose, tmp_path):
    branch = (
        "+fusion.branch_encoders.flow_depth={_target_: egofusion.models.encoders.build_encoder,"
        " _partial_: true, name: resnet34, pretrained: true}"
    )
    cfg = compose([branch], output_dir=tmp_path)
    with pytest.raises(PretrainedWeightsMissing) as info:
        pipeline.validate_config(cfg)
    _assert_message(str(info.value), torch_home, "resnet34", "resnet34-b627a593.pth")


@pytest.mark.e2e
def test_train_paper_stops_before_any_data_work(tmp_path, run_train, monkeypatch):
    """The app itself: a non-zero exit with the message, before the world or the cache."""
    home = tmp_path / "torch_home"
    monkeypatch.setenv("TORCH_HOME", str(home))  # the child inherits this process's environment
    overrides = [
        "experiment=paper",
        f"data.cache_dir={tmp_path / 'cache'}",
        f"hydra.run.dir={tmp_path / 'run'}",
    ]
    proc = run_train(overrides, cwd=tmp_path, expect_rc=None)
    assert proc.returncode != 0
    _assert_message(proc.stderr, home)
    assert "PretrainedWeightsMissing" in proc.stderr
    assert not (tmp_path / "cache").exists()  # no world generated, no cache written
    assert not (home / "hub").exists()  # nothing downloaded
