"""The options for a cheaper CPU training step, timed against today's step in one process.

    OMP_NUM_THREADS=2 python benchmarks/bench_train_step.py [--size cpu|full] [--repeats 7]
        [--steps 8] [--options eager,channels_last,compile] [--json out.json]

Every option runs the default model (intermediate fusion, two ResNet18 encoders, per-DoF heads;
``egofusion.bench.models``) on the same random batch, the whole step (zero_grad, forward, loss,
backward, fused AdamW), ``--steps`` steps per repetition after a warm-up, the options
interleaved repetition by repetition so that load on the machine weighs on all alike:

- ``eager``: today's step (float32, contiguous NCHW);
- ``channels_last``: model and 4-D inputs in channels_last (NHWC) memory format, which
  oneDNN's convolutions take without reordering (``channels_last=true`` in the config);
- ``compile``: ``torch.compile`` (inductor) of the model, fp32 NCHW; its compile time is
  reported apart (``compile_s``), as a run pays it once;
- ``compile_channels_last``: both;
- ``flush_denormal``: ``torch.set_flush_denormal(True)`` around the step (denormal floats
  flushed to zero: a slow path on x86 when tiny gradients or weights appear);
- ``no_mkldnn``: ``torch.backends.mkldnn`` off around the step (ATen's own convolutions instead
  of oneDNN's, which can win at the CPU preset's small spatial sizes);
- ``branch_threads``: the model's ``branch_threads`` (``models/parallel.py``, the config's
  ``branch_threads``): the two encoders (rgb | flow+depth) side by side, each in a thread of its
  own with torch at one thread, forward and backward; the head and AdamW in the main thread.
  Inter-op instead of intra-op parallelism: where a two-thread convolution at the CPU preset's
  small sizes barely beats one thread, two branches on two cores can.

Reported per option: median step ms with range, the speed-up over ``eager`` (paired per
repetition, median and range) and the speed-up's fraction of repetitions above 1. The CPU
(model, flags) heads the output, so a figure is never read without its machine. ``--size cpu``
is the CPU preset's crop (27x144, batch 12), ``full`` the paper's (219x1152, batch 4).
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path

OPTIONS = (
    "eager",
    "channels_last",
    "compile",
    "compile_channels_last",
    "flush_denormal",
    "no_mkldnn",
    "branch_threads",
)
SIZES = {"cpu": ((27, 144), 12), "full": ((219, 1152), 4)}


def step_context(option: str):
    """The global switch an option turns on while its steps run (and off after)."""
    import contextlib

    import torch

    if option == "no_mkldnn":
        return torch.backends.mkldnn.flags(enabled=False)
    if option == "branch_threads":

        @contextlib.contextmanager
        def one_thread():
            before = torch.get_num_threads()
            torch.set_num_threads(1)
            try:
                yield
            finally:
                torch.set_num_threads(before)

        return one_thread()
    if option == "flush_denormal":

        @contextlib.contextmanager
        def flushed():
            torch.set_flush_denormal(True)
            try:
                yield
            finally:
                torch.set_flush_denormal(False)

        return flushed()
    return contextlib.nullcontext()


def build(option: str, base, batch):
    import torch

    from egofusion.bench.models import optimizer_factory, to_channels_last

    model = copy.deepcopy(base)
    b = batch
    if "channels_last" in option:
        model = model.to(memory_format=torch.channels_last)
        b = to_channels_last(batch)
    model.train()
    model.branch_threads = option == "branch_threads"  # models/parallel.py, as the config's
    opt = optimizer_factory()(params=model.parameters())
    run_model = torch.compile(model) if option.startswith("compile") else model
    return run_model, opt, b


def main(argv: list[str] | None = None) -> int:
    import torch

    from egofusion.bench.models import build_model, pose_loss, random_batch, train_step
    from egofusion.bench.report import write_json
    from egofusion.bench.stats import paired_ratios, spread
    from egofusion.bench.suite import finish_host_info, host_info
    from egofusion.provenance import provenance

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--size", choices=sorted(SIZES), default="cpu")
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--steps", type=int, default=8, help="timed steps per repetition")
    p.add_argument("--options", default="eager,channels_last,compile")
    p.add_argument("--json", type=Path)
    a = p.parse_args(argv)
    options = [o.strip() for o in a.options.split(",") if o.strip()]
    unknown = sorted(set(options) - set(OPTIONS))
    if unknown or "eager" not in options:
        p.error(f"--options: choose from {', '.join(OPTIONS)}, eager included; got {unknown}")
    started = time.time()
    hw, bs = SIZES[a.size]
    host = {**host_info(), "threads": torch.get_num_threads()}
    print(json.dumps({"host": host}), file=sys.stderr)
    torch.manual_seed(0)
    base = build_model("resnet18")
    batch = random_batch(bs, hw)
    loss_fn = pose_loss()
    runs, compile_s = {}, {}
    for o in options:
        model, opt, b = build(o, base, batch)
        t0 = time.perf_counter()
        with step_context(o):
            for _ in range(2):  # warm-up; for compile, the compilation itself (fwd + bwd)
                train_step(model, loss_fn, opt, b)
        if o.startswith("compile"):
            compile_s[o] = round(time.perf_counter() - t0, 1)
            print(f"{o}: compiled and warmed up in {compile_s[o]} s", file=sys.stderr)
        runs[o] = {"model": model, "opt": opt, "batch": b, "ms": []}
    for r in range(a.repeats):
        order = options if r % 2 == 0 else options[::-1]
        for o in order:
            v = runs[o]
            with step_context(o):
                t0 = time.perf_counter()
                for _ in range(a.steps):
                    train_step(v["model"], loss_fn, v["opt"], v["batch"])
                v["ms"].append(1e3 * (time.perf_counter() - t0) / a.steps)
        print(f"repeat {r + 1}/{a.repeats} done", file=sys.stderr)
    base_ms = runs["eager"]["ms"]
    result = {
        "benchmark": "bench_train_step",
        "host": host,
        "size": a.size,
        "input_hw": list(hw),
        "batch_size": bs,
        "steps_per_repeat": a.steps,
        "repeats": a.repeats,
        "compile_s": compile_s,
        "options": {},
    }
    for o in options:
        ms = runs[o]["ms"]
        ratios = paired_ratios(ms, base_ms)  # eager ms / option ms: > 1 is faster
        result["options"][o] = {
            **spread("step_ms", ms),
            **spread("speedup_over_eager", [1.0 / x for x in ratios]),
            "faster_in": f"{sum(b > m for m, b in zip(ms, base_ms, strict=True))}/{len(ms)}",
            "step_ms_per_repeat": [round(x, 1) for x in ms],
        }
    finish_host_info(host)
    result["provenance"] = provenance(started=started)
    if a.json:
        write_json(a.json, result)
    print(json.dumps(result, indent=1, default=float))
    print(
        "\n".join(
            f"{o:24s} {v['step_ms']:8.1f} ms  x{v['speedup_over_eager']:.3f} "
            f"[{v['speedup_over_eager_min']:.3f} .. {v['speedup_over_eager_max']:.3f}] "
            f"faster in {v['faster_in']}"
            for o, v in result["options"].items()
        ),
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
