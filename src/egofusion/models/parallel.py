"""Branch threads: a fusion stage's encoders side by side, one thread each, forward and backward.

The default model has two equal encoders (rgb | flow+depth) that share nothing until their
features are concatenated. At the CPU preset's small inputs (27x144) a convolution barely runs
faster on two intra-op threads than on one, so on two cores two branches at one thread each do
better than one branch after the other at two threads: inter-op instead of intra-op parallelism
(``python benchmarks/bench_train_step.py --options eager,branch_threads``, docs/PERFORMANCE.md).

:func:`branch_features` runs each encoder in a thread of a process-wide pool. With gradients on,
it is one autograd function: its forward builds each branch's graph in that branch's thread,
its backward runs each branch's backward (``torch.autograd.grad``) in that thread too; autograd
runs such calls of separate graphs concurrently on the CPU. The gradients are those of the
branches run one after the other. Grad mode and inference mode are carried into the threads;
autocast is not (``pipeline.runtime.resolve_branch_threads`` leaves branch threads off under
bf16).
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor

import torch
from torch import Tensor, nn

__all__ = ["branch_features", "branch_pool"]

_POOL: tuple[ThreadPoolExecutor, int] | None = None  # the pool and its size
_POOL_LOCK = threading.Lock()


def branch_pool(workers: int = 2) -> ThreadPoolExecutor:
    """The process-wide pool of branch threads (made once, again only to grow)."""
    global _POOL
    with _POOL_LOCK:
        if _POOL is None or _POOL[1] < workers:
            pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="egofusion-branch")
            _POOL = (pool, workers)
        return _POOL[0]


def _in_threads(fns: Sequence[Callable[[], object]]) -> list:
    """Run ``fns`` in the branch pool, the first in the calling thread; results in order."""
    futures = [branch_pool(len(fns)).submit(fn) for fn in fns[1:]]
    first = fns[0]()
    return [first, *(f.result() for f in futures)]


def _encode(enc: nn.Module, x: Tensor, grad: bool, inference: bool) -> Tensor:
    """``enc(x)`` in a branch thread, under the caller's grad and inference modes (both are
    thread-local in torch)."""
    with torch.inference_mode(inference), torch.set_grad_enabled(grad):
        return enc(x)


def _encoders_in_threads(encoders, inputs, grad: bool, inference: bool = False) -> list[Tensor]:
    calls = [
        functools.partial(_encode, e, x, grad, inference)
        for e, x in zip(encoders, inputs, strict=True)
    ]
    return _in_threads(calls)


def branch_features(encoders: Sequence[nn.Module], inputs: Sequence[Tensor]) -> list[Tensor]:
    """``[encoder(x) for encoder, x in zip(encoders, inputs)]``, the encoders in threads."""
    if not torch.is_grad_enabled():
        return _encoders_in_threads(encoders, inputs, False, torch.is_inference_mode_enabled())
    params = [[p for p in enc.parameters() if p.requires_grad] for enc in encoders]
    flat = [p for group in params for p in group]
    return list(
        _BranchFunction.apply(list(encoders), [len(g) for g in params], len(inputs), *inputs, *flat)
    )


class _BranchFunction(torch.autograd.Function):
    """Forward: each encoder in its thread, with its own graph; backward: each graph's
    backward in its thread, the gradients of its parameters returned to autograd."""

    @staticmethod
    def forward(ctx, encoders, counts, n_inputs, *tensors):  # noqa: D102
        inputs, params = tensors[:n_inputs], tensors[n_inputs:]
        feats = _encoders_in_threads(encoders, inputs, grad=True)
        groups, start = [], 0
        for n in counts:
            groups.append(tuple(params[start : start + n]))
            start += n
        ctx.feats, ctx.groups, ctx.n_inputs = feats, groups, n_inputs
        return tuple(f.detach() for f in feats)

    @staticmethod
    def backward(ctx, *grads):  # noqa: D102
        def backward(feat: Tensor, group: tuple, grad: Tensor) -> Callable[[], tuple]:
            def run() -> tuple:
                if not group or grad is None:
                    return (None,) * len(group)
                return torch.autograd.grad(feat, group, grad_outputs=grad, allow_unused=True)

            return run

        per_branch = _in_threads(
            [backward(f, g, d) for f, g, d in zip(ctx.feats, ctx.groups, grads, strict=True)]
        )
        ctx.feats = None  # the branch graphs go with their backward
        flat = [g for group in per_branch for g in group]
        return (None, None, None, *([None] * ctx.n_inputs), *flat)
