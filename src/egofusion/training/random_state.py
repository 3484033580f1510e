"""The process's random streams, carried in ``last.ckpt`` so that a resumed run draws what the
uninterrupted run would have drawn.

A training step draws from the process-wide generators: the augmentation draws of
``modalities/`` (``torch.rand``, ``uniform``, ``field_generator``'s seed: the torch CPU stream,
in the main process with ``data.num_workers=0``), dropout masks (torch CPU, or each CUDA
device's stream on a GPU), and whatever numpy or Python's ``random`` a plugin uses. A resumed
run reseeds all of them with ``seed`` and builds the model again, so without this state its
epochs after the checkpoint would draw the first epoch's numbers again.

The loaders' workers are seeded from the loader's own generator (``data/loaders.py``), not
from these streams, and that generator's state is the data module's to carry.
"""

from __future__ import annotations

import random
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

__all__ = ["capture", "restore"]


def capture() -> dict[str, Any]:
    """The states of the torch CPU, CUDA (where initialised), numpy and Python generators."""
    state: dict[str, Any] = {
        "torch": torch.get_rng_state(),
        "numpy": np.random.get_state(),
        "python": random.getstate(),
    }
    # A process that never touched CUDA has drawn nothing from it; asking would initialise it.
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def restore(state: Mapping[str, Any]) -> list[str]:
    """Set the generators to ``state`` (from :func:`capture`); the streams it could not set.

    A CUDA state is set only where this process has as many devices as the one that saved it
    (a run resumed on another machine draws its GPU streams afresh; it says so).
    """
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])
    cuda = state.get("cuda")
    if cuda is None:
        return []
    if torch.cuda.is_available() and torch.cuda.device_count() == len(cuda):
        torch.cuda.set_rng_state_all(cuda)
        return []
    return [f"cuda ({len(cuda)} devices saved, {torch.cuda.device_count()} here)"]
