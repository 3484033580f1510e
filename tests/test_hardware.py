"""What the CPU computes natively, and the warning for training in an emulated precision."""

from __future__ import annotations

import logging
import types

import pytest

from egofusion import hardware
from egofusion.training import precision


def test_host_cpu_names_the_model_and_the_flags_of_interest():
    cpu = hardware.host_cpu()
    assert cpu["cpu_model"] and cpu["cpu_cores"] >= 1
    assert tuple(cpu["cpu_flags"]) == hardware.FLAGS_OF_INTEREST
    assert cpu["native"]["fp32"] is True
    assert cpu["native"]["bf16"] == bool(hardware.cpu_flags() & {"avx512_bf16", "amx_bf16"})
    with pytest.raises(ValueError, match="precision must be one of"):
        hardware.native_precision("fp8")


def test_cpu_slug_names_the_model_and_the_widest_vector_extension():
    xeon = {"cpu_model": "Intel(R) Xeon(R) Processor @ 2.00GHz", "cpu_flags": {"avx512f": True}}
    assert hardware.cpu_slug(xeon) == "intel-xeon-avx512"
    amx = {
        "cpu_model": "Intel(R) Xeon(R) Platinum 8480+",
        "cpu_flags": {"avx512f": 1, "amx_tile": 1},
    }
    assert hardware.cpu_slug(amx) == "intel-xeon-platinum-8480-amx"
    epyc = {"cpu_model": "AMD EPYC 7B13 64-Core Processor", "cpu_flags": {"avx2": True}}
    assert hardware.cpu_slug(epyc) == "amd-epyc-7b13-64-core-avx2"
    assert hardware.cpu_slug({"cpu_model": "AMD EPYC", "cpu_flags": {"avx2": False}}) == "amd-epyc"
    assert hardware.cpu_slug({}) == "unknown"
    assert hardware.cpu_slug(hardware.host_cpu())  # this CPU's block has a name


def test_classify_needs_both_a_missing_instruction_and_a_slow_probe(monkeypatch):
    monkeypatch.setattr(hardware, "cpu_flags", lambda: frozenset({"avx2", "fma"}))
    bf16 = hardware.classify("bf16", 0.29, 116.0)  # the AVX2 EPYC of issue 24
    assert bf16["emulated"] and round(bf16["slowdown"]) == 400
    # int8 without VNNI but faster than fp32 (fbgemm's AVX2 kernels): not emulated.
    assert not hardware.classify("int8", 233.0, 116.0)["emulated"]
    monkeypatch.setattr(hardware, "cpu_flags", lambda: frozenset({"avx512_bf16"}))
    assert not hardware.classify("bf16", 10.0, 116.0)["emulated"]  # native, however slow


def test_probe_measures_both_precisions():
    fp32 = hardware.probe_gemm_gflops("fp32", n=64, repeats=1)
    bf16 = hardware.probe_gemm_gflops("bf16", n=64, repeats=1)
    assert fp32 > 0 and bf16 > 0


def test_bf16_on_a_cpu_that_emulates_it_warns_with_the_measured_factor(monkeypatch):
    monkeypatch.setattr(precision, "cpu_supports_bf16", lambda: False)
    status = {"emulated": True, "slowdown": 412.0, "gflops": 0.28, "gflops_fp32": 115.4}
    monkeypatch.setattr(precision, "precision_status", lambda p: {**status, "probe_n": 256})
    message = precision.emulated_bf16_warning("bf16-mixed")
    assert "412x slower" in message and "0.3 against 115.4 GFLOP/s" in message
    assert "trainer.precision=32-true" in message
    assert precision.emulated_bf16_warning("32-true") is None
    monkeypatch.setattr(precision, "cpu_supports_bf16", lambda: True)
    assert precision.emulated_bf16_warning("bf16-mixed") is None


def test_warning_on_this_cpu_matches_its_flags():
    message = precision.emulated_bf16_warning("bf16-mixed")
    if precision.cpu_supports_bf16():
        assert message is None
    else:  # this CPU emulates bf16: the probe measured a factor
        assert message is not None and "x slower than float32" in message


def test_module_warns_at_fit_on_a_cpu_trainer(monkeypatch, caplog):
    from lightning.pytorch.accelerators import CPUAccelerator

    from egofusion.training.module import EgomotionModule

    monkeypatch.setattr(precision, "emulated_bf16_warning", lambda p: f"slow {p}")
    module = EgomotionModule.__new__(EgomotionModule)
    trainer = types.SimpleNamespace(
        accelerator=CPUAccelerator(), precision="bf16-mixed", global_rank=0
    )
    monkeypatch.setattr(EgomotionModule, "trainer", property(lambda self: trainer))
    with caplog.at_level(logging.WARNING, logger="egofusion"):
        module._warn_if_precision_is_emulated()
    assert "slow bf16-mixed" in caplog.text
