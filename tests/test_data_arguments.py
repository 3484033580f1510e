"""The data module's helpers as plain functions: argument checks, roots, splits, statistics."""

from __future__ import annotations

import numpy as np
import pytest

from egofusion.data.arguments import (
    check_window_stride,
    check_worlds,
    implied_pair_rgb,
    requested_sequences,
)
from egofusion.data.records import given_inputs
from egofusion.data.splits import sequence_seed, split_blocks, split_frames, split_sequences
from egofusion.data.worlds import shares_root, world_root


def test_requested_sequences_are_two_digit_deduplicated_and_disjoint():
    assert requested_sequences([9, "09", 10], ["1"]) == (["09", "10"], ["01"])
    with pytest.raises(ValueError, match="sequence 09 is in both data.train_sequences"):
        requested_sequences(["09"], [9])


def test_world_checks_and_roots():
    assert check_worlds("synthetic", "randomized", None) == ("randomized", "randomized")
    with pytest.raises(ValueError, match="only data.source=synthetic has other worlds"):
        check_worlds("kitti", "default", "randomized")
    assert shares_root("kitti", "default", "default")
    assert shares_root("synthetic", "randomized", "randomized")
    assert not shares_root("synthetic", "randomized", "default")
    with pytest.raises(ValueError, match="data.root is not set"):
        world_root(
            source="kitti",
            root=None,
            preset=None,
            synth_seed=0,
            world="default",
            cache_dir="unused",
            progress=False,
        )


def test_window_stride_and_pair_rgb():
    assert check_window_stride(None) == 1 and check_window_stride(3) == 3
    with pytest.raises(ValueError, match=r"data.window_stride=0: must be >= 1"):
        check_window_stride(0)
    assert implied_pair_rgb(["rgb"], False) and not implied_pair_rgb(["rgb", "flow"], False)
    assert implied_pair_rgb(["rgb", "flow"], True)


@pytest.mark.parametrize("val_split", ["blocks", "random"])
def test_split_sequences_splits_each_sequence_on_its_own_seed(val_split):
    n_pairs = {"00": 40, "04": 25}
    train, val = split_sequences(
        n_pairs, seed=3, val_split=val_split, val_fraction=0.2, window=2, val_blocks=2
    )
    for s, n in n_pairs.items():
        seed = sequence_seed(3, s)
        tr, va = (
            split_blocks(n, 0.2, seed, 2, 2)
            if val_split == "blocks"
            else split_frames(n, 0.2, seed, 2)
        )
        assert [t for ss, t in train if ss == s] == [int(t) for t in tr]
        assert [t for ss, t in val if ss == s] == [int(t) for t in va]
    # A sequence's split does not depend on the others present.
    alone, _ = split_sequences(
        {"04": 25}, seed=3, val_split=val_split, val_fraction=0.2, window=2, val_blocks=2
    )
    assert alone == [ix for ix in train if ix[0] == "04"]


def test_given_inputs():
    stats, targets = given_inputs(None, [1, 2, 3], None)
    assert stats is None and targets["std"] is None
    np.testing.assert_array_equal(targets["mean"], [1.0, 2.0, 3.0])
    assert targets["mean"].dtype == np.float64
