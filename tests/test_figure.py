"""Fig. 3.3 (RGB, flow, LiDAR depth) for a factory sequence, through the API and the CLI."""

from __future__ import annotations

import numpy as np
import pytest

from egofusion.data.figure import flow_to_rgb, main, make_figure
from egofusion.data.kitti import read_image
from egofusion.testing.kitti_fixture import write_kitti_sequence


def test_make_figure_writes_png(tmp_path):
    write_kitti_sequence(tmp_path / "data", "00", n_frames=3, size=(124, 38))
    out = make_figure(tmp_path / "data", "00", 1, tmp_path / "fig" / "f.png")
    img = read_image(out)
    assert img.shape[0] > 300 and img.shape[1] > 300
    assert img.std() > 10  # not blank


def test_figure_without_velodyne_and_cli(tmp_path, capsys):
    write_kitti_sequence(tmp_path, "03", n_frames=2, with_velodyne=False, with_poses=False)
    out = tmp_path / "f03.png"
    args = ["--root", str(tmp_path), "--sequence", "03", "--frame", "0", "--out", str(out)]
    assert main([*args, "--flow", "farneback"]) == 0
    assert out.is_file() and str(out) in capsys.readouterr().out
    assert main(["--root", str(tmp_path), "--sequence", "03", "--frame", "1"]) == 2
    assert "frame 1 out of range" in capsys.readouterr().err
    assert main(["--root", str(tmp_path / "nope"), "--sequence", "00"]) == 2
    assert "data_odometry_color" in capsys.readouterr().err


def test_flow_to_rgb_white_at_zero():
    rgb = flow_to_rgb(np.zeros((4, 5, 2), np.float32))
    assert rgb.shape == (4, 5, 3) and rgb.dtype == np.uint8 and (rgb == 255).all()


@pytest.mark.parametrize("frame", [-1, 2])
def test_frame_range(tmp_path, frame):
    write_kitti_sequence(tmp_path, "00", n_frames=3)
    with pytest.raises(ValueError, match="out of range"):
        make_figure(tmp_path, "00", frame, tmp_path / "x.png")


def test_flow_wheel_is_the_key_of_flow_to_rgb():
    from egofusion.data.figure import flow_wheel

    wheel = flow_wheel(51)
    c = 25
    assert wheel.shape == (51, 51, 3) and wheel.dtype == np.uint8
    assert (wheel[c, c] == 255).all() and (wheel[0, 0] == 255).all()  # zero flow; outside
    # the rim shows the colour of the largest flow in its direction (u right, v down)
    for (row, col), flow in (((c, 50), (1.0, 0.0)), ((50, c), (0.0, 1.0)), ((c, 0), (-1.0, 0.0))):
        ref = flow_to_rgb(np.array([[flow, (0.0, 0.0)]], np.float32))[0, 0]
        np.testing.assert_allclose(wheel[row, col].astype(int), ref.astype(int), atol=2)
    assert not np.array_equal(wheel[c, 50], wheel[50, c])


def test_flow_panel_carries_the_colour_wheel_key():
    from matplotlib.figure import Figure

    from egofusion.data.figure import _flow_key

    ax = Figure().add_subplot()
    _flow_key(ax, 12.3)
    (key,) = [child for child in ax.child_axes if child.get_gid() == "flow_key"]
    assert "12.3 px" in key.get_xlabel() and key.images
