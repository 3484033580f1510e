"""Train/validation splits of a sequence's frame pairs: random or leak-free contiguous blocks.

Validation comes from the data module's training sequences (:func:`split_sequences`):

- ``val_split="blocks"`` (default, :func:`split_blocks`): each training sequence gives a few
  contiguous validation blocks (about ``val_fraction`` of its pairs, placement seeded) and the
  training pair on either side of a block is dropped, so no raw frame is read by both a
  training and a validation sample, windows included (:func:`~egofusion.data.datasets.raw_frames`).
- ``val_split="random"`` (:func:`split_frames`): the dissertation's protocol, ~15 % of the pairs
  drawn at random (contiguous chunks of ``window`` pairs for windows). A validation pair then
  shares its frames with its training neighbours.
"""

from __future__ import annotations

import zlib
from collections.abc import Mapping

import numpy as np

__all__ = [
    "VAL_SPLITS",
    "check_fraction",
    "sequence_seed",
    "split_frames",
    "split_blocks",
    "split_sequences",
]

VAL_SPLITS = ("blocks", "random")


def check_fraction(val_fraction: float) -> None:
    """Raise on a ``data.val_fraction`` outside ``[0, 1)``."""
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(
            f"data.val_fraction={val_fraction}: expected 0 <= val_fraction < 1 (the share of "
            "each training sequence held out for validation, 0.15 by default)"
        )


def split_frames(
    n_frames: int, val_fraction: float, seed: int, chunk: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """Random train/val split of samples ``0..n_frames-1``; returns sorted ``(train, val)``.

    The dissertation's protocol (``data.val_split=random``). ``chunk > 1`` splits contiguous
    blocks of ``chunk`` samples instead of single ones (for windows). About
    ``round(val_fraction * blocks)`` blocks go to validation, at least one when
    ``val_fraction > 0`` and there are two or more blocks; a trailing block shorter than
    ``chunk`` stays in training. Deterministic in ``seed``. Neighbouring training and
    validation samples share a raw frame (sample t reads frames t and t+1).
    """
    check_fraction(val_fraction)
    if chunk < 1:
        raise ValueError(f"chunk={chunk}: expected >= 1")
    n_blocks = -(-n_frames // chunk) if n_frames > 0 else 0
    n_val = int(round(val_fraction * n_blocks))
    if val_fraction > 0 and n_val == 0 and n_blocks >= 2:
        n_val = 1
    n_val = min(n_val, max(n_blocks - 1, 0))
    # A trailing partial block (fewer than `chunk` samples) holds no whole window, so it is
    # never drawn for validation while full blocks exist: otherwise a short sequence whose
    # only val block is that one gets no validation window at all.
    n_full = n_frames // chunk
    candidates = n_full if 0 < n_full < n_blocks else n_blocks
    rng = np.random.default_rng(seed)
    val_blocks = np.zeros(n_blocks, dtype=bool)
    val_blocks[rng.permutation(candidates)[:n_val]] = True
    is_val = np.repeat(val_blocks, chunk)[:n_frames]
    idx = np.arange(n_frames)
    return idx[~is_val], idx[is_val]


def split_blocks(
    n_pairs: int, val_fraction: float, seed: int, window: int = 1, n_blocks: int = 3
) -> tuple[np.ndarray, np.ndarray]:
    """Leak-free split of the pairs ``0..n_pairs-1`` of one sequence; returns sorted ``(train, val)``.

    ``round(val_fraction * n_pairs)`` pairs (at least ``window``, so validation holds a whole
    window) go to validation in up to ``n_blocks`` contiguous blocks of at least
    ``max(window, 2)`` pairs. The sequence is cut into as many equal segments and block k is
    placed at a seeded random offset inside segment k, so the blocks spread over the sequence.

    Pair t reads frames t and t+1, so a block of pairs ``[a, b)`` reads frames ``a..b``; the
    training pairs ``a-1`` and ``b`` would read frames ``a`` and ``b`` too and are dropped
    (they are in neither output). Training windows are cut from runs of consecutive training
    pairs, so they never reach a validation frame either.
    """
    check_fraction(val_fraction)
    if window < 1 or n_blocks < 1:
        raise ValueError(f"window={window}, n_blocks={n_blocks}: both must be >= 1")
    idx = np.arange(max(n_pairs, 0))
    n_val = int(round(val_fraction * n_pairs))
    if val_fraction == 0 or n_pairs <= 0:
        return idx, idx[:0]
    n_val = min(max(n_val, window), n_pairs)
    k = max(1, min(n_blocks, n_val // max(window, 2)))
    lengths = [n_val // k + (1 if i < n_val % k else 0) for i in range(k)]
    bounds = [round(i * n_pairs / k) for i in range(k + 1)]
    rng = np.random.default_rng(seed)
    is_val = np.zeros(n_pairs, dtype=bool)
    for i, length in enumerate(lengths):
        lo, hi = bounds[i], max(bounds[i], bounds[i + 1] - length)
        a = min(int(rng.integers(lo, hi + 1)), n_pairs - length)
        is_val[a : a + length] = True
    # Guard pairs: training pairs that read a validation frame.
    touches = is_val.copy()
    touches[:-1] |= is_val[1:]  # pair t-1 reads frame t, the first frame of val pair t
    touches[1:] |= is_val[:-1]  # pair t+1 reads frame t+1, the last frame of val pair t
    return idx[~touches], idx[is_val]


def sequence_seed(seed: int, seq: str) -> int:
    """The split seed of sequence ``seq``: independent of which other sequences are present."""
    return zlib.crc32(f"{seed}:{seq}".encode())


def split_sequences(
    n_pairs: Mapping[str, int],
    *,
    seed: int,
    val_split: str,
    val_fraction: float,
    window: int,
    val_blocks: int,
) -> tuple[list[tuple[str, int]], list[tuple[str, int]]]:
    """Train and validation ``(sequence, pair)`` indices of the training sequences (``n_pairs``
    per id, in order), each split by ``val_split`` with its own seed (:func:`sequence_seed`)."""
    train_idx: list[tuple[str, int]] = []
    val_idx: list[tuple[str, int]] = []
    for s, n in n_pairs.items():
        s_seed = sequence_seed(seed, s)
        if val_split == "blocks":
            tr, va = split_blocks(n, val_fraction, s_seed, window, val_blocks)
        else:
            tr, va = split_frames(n, val_fraction, s_seed, window)
        train_idx += [(s, int(t)) for t in tr]
        val_idx += [(s, int(t)) for t in va]
    return train_idx, val_idx
