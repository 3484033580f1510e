"""egofusion.testing.kitti_fixture: the sequences it writes read back as valid KITTI."""

from __future__ import annotations

import numpy as np
import pytest

from egofusion.data.kitti import open_sequence
from egofusion.testing.kitti_fixture import KITTI_SIZES, hdl64_scan, write_kitti_sequence


def test_real_sized_sequence_without_poses(tmp_path):
    size = KITTI_SIZES[2]  # 1226x370, sequences 04-21
    seq_dir = write_kitti_sequence(
        tmp_path, "11", n_frames=2, size=size, realistic_scan=True, with_poses=False
    )
    assert seq_dir == tmp_path / "sequences" / "11"
    assert not (tmp_path / "poses").exists()
    seq = open_sequence(tmp_path, "11", require_poses=False)
    assert len(seq) == 2 and seq.image_size == size
    scan = seq.scan(0)
    assert scan.shape == (64 * 1900, 4)  # about a real HDL-64E scan
    # Ground returns 1.73 m below the sensor, obstacles within 4-80 m.
    assert scan[:, 2].min() > -1.9 and 3.0 < float(abs(scan[:, :2]).max()) < 81.0
    assert seq.depth(0).max() > 0  # some points land in the image


def test_deterministic_and_options(tmp_path):
    a = write_kitti_sequence(tmp_path / "a", n_points=1000, seed=3, with_velodyne=True)
    b = write_kitti_sequence(tmp_path / "b", n_points=1000, seed=3)
    c = write_kitti_sequence(tmp_path / "c", seed=4, with_velodyne=False)
    for name in ("image_2/000003.png", "velodyne/000001.bin", "calib.txt"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    assert np.fromfile(a / "velodyne/000000.bin", np.float32).size == 4 * 1024  # 16 x 64 beams
    assert not (c / "velodyne").exists()
    assert (a / "image_2/000000.png").read_bytes() != (c / "image_2/000000.png").read_bytes()
    with pytest.raises(ValueError, match="n_azimuth"):
        hdl64_scan(np.random.default_rng(0), 0)
