"""``peak_rss_gib``: peak RSS of a fresh subprocess training the default model at 219x1152.

``VmHWM`` of the child's own address space is the figure; the ``ru_maxrss`` figures are kept for
comparison (Linux carries them over ``execve``, so they include the parent's peak at fork).
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from egofusion.bench.models import (
    build_model,
    crop_hw,
    optimizer_factory,
    pose_loss,
    random_batch,
    train_step,
)
from egofusion.bench.settings import BenchSettings

__all__ = ["measure_peak_rss"]


def _rss_child(spec: str) -> None:
    """Run in a fresh interpreter: train ``steps`` steps, print peak RSS and step times (JSON)."""
    import torch

    cfg = json.loads(spec)
    kib = _vm_hwm_kib() or resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    torch.manual_seed(0)
    model = build_model(cfg["encoder"]).train()
    batch = random_batch(cfg["batch"], tuple(cfg["hw"]))
    opt = optimizer_factory()(params=model.parameters())
    loss_fn = pose_loss()
    before = _vm_hwm_kib() or resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    times = []
    for _ in range(cfg["steps"]):
        t0 = time.perf_counter()
        train_step(model, loss_fn, opt, batch)
        times.append(time.perf_counter() - t0)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(
        json.dumps(
            {
                "hwm_kib": _vm_hwm_kib(),
                "imports_kib": kib,
                "before_kib": before,
                "ru_maxrss_kib": peak,
                "step_s": times,
            }
        )
    )


def _vm_hwm_kib() -> int | None:
    """Peak RSS of this process's own address space (``VmHWM``), None where /proc is absent.

    Preferred over ``ru_maxrss``: Linux carries ``ru_maxrss`` over ``execve``, so a child
    started from a large parent reports at least the parent's peak at fork time.
    """
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    except OSError:
        pass
    return None


def measure_peak_rss(s: BenchSettings) -> dict[str, Any]:
    hw = crop_hw(s.paper_size, s.paper_scale)
    spec = json.dumps(
        {"encoder": s.encoder, "batch": s.rss_batch, "hw": list(hw), "steps": s.rss_steps}
    )
    code = "import sys; from egofusion.bench.rss import _rss_child; _rss_child(sys.argv[1])"
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    proc = subprocess.run(
        [sys.executable, "-c", code, spec], capture_output=True, text=True, check=False
    )
    if proc.returncode != 0:
        raise RuntimeError(
            f"peak-RSS subprocess failed (rc {proc.returncode}):\n{proc.stderr[-2000:]}"
        )
    child = json.loads(proc.stdout.strip().splitlines()[-1])
    children_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    gib = 1024.0**2  # ru_maxrss is in KiB on Linux
    peak_kib = child["hwm_kib"] if child["hwm_kib"] is not None else child["ru_maxrss_kib"]
    return {
        "peak_rss_gib": peak_kib / gib,
        "peak_rss_source": "VmHWM" if child["hwm_kib"] is not None else "ru_maxrss",
        "rss_after_imports_gib": child["imports_kib"] / gib,
        "rss_model_built_gib": child["before_kib"] / gib,
        "child_ru_maxrss_gib": child["ru_maxrss_kib"] / gib,
        # Both ru_maxrss figures include the parent's peak at fork (kept over execve) and,
        # for RUSAGE_CHILDREN, every child waited for so far (DataLoader workers included).
        "rusage_children_max_gib": children_kib / gib,
        "rusage_children_max_before_gib": before / gib,
        "step_s": [round(x, 3) for x in child["step_s"]],
        "samples_per_s_last_step": s.rss_batch / child["step_s"][-1],
        "batch_size": s.rss_batch,
        "input_hw": list(hw),
        "steps": s.rss_steps,
    }
