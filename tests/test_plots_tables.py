"""Evaluation figures (PNG written, figure returned) and result tables (Markdown, CSV)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure

from egofusion.evaluation.plots import (
    plot_metric_boxplots,
    plot_overlay,
    plot_rpe_over_time,
    plot_segment_boxplots,
    plot_trajectories,
    segment_distributions,
)
from egofusion.evaluation.tables import (
    comparison_table,
    robustness_table,
    to_markdown,
    write_comparison_table,
    write_robustness_table,
)
from egofusion.geometry import se2_to_se3
from egofusion.metrics.odometry import t_rel_r_rel

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _traj(n=120, scale=1.0, yaw_gain=1.0):
    k = np.arange(n)
    yaw = 0.5 * np.sin(k / 30.0) * yaw_gain
    return se2_to_se3(np.cumsum(np.sin(yaw)) * scale, np.cumsum(np.cos(yaw)) * scale, yaw)


def _is_png(path) -> bool:
    return path.is_file() and path.read_bytes()[:8] == PNG_MAGIC


def _m(t, r, a, pt, pr):
    return {"t_rel": t, "r_rel": r, "ate": a, "rpe_trans": pt, "rpe_rot": pr}


METRICS = {
    "fusion": {"09": _m(11.0, 5.0, 20.0, 0.06, 0.20), "10": _m(15.0, 6.0, 12.0, 0.07, 0.25)},
    "deepvo": {"09": _m(30.0, 4.0, 40.0, 0.10, 0.30), "10": _m(math.nan, 9.0, 30.0, 0.05, 0.31)},
}


# ------------------------------------------------------------------------------ plots


def test_plots_write_pngs_and_return_figures(tmp_path):
    gt = _traj()
    preds = {"fusion": _traj(scale=1.05), "deepvo": _traj(yaw_gain=1.2)}
    figs = {
        "traj.png": plot_trajectories(gt, preds, tmp_path / "traj.png", title="seq 09"),
        "rpe.png": plot_rpe_over_time(gt, preds, tmp_path / "rpe.png", dt=0.1),
        "box.png": plot_metric_boxplots(METRICS, tmp_path / "box.png"),
        "overlay.png": plot_overlay(gt, preds, tmp_path / "sub" / "overlay.png"),
    }
    for name, fig in figs.items():
        assert isinstance(fig, Figure)
        assert _is_png(tmp_path / name if name != "overlay.png" else tmp_path / "sub" / name)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["box.png", "rpe.png", "sub", "traj.png"]
    assert not [p for p in tmp_path.rglob(".*")]  # no temporary files left
    # no path: nothing written, the figure still comes back
    assert isinstance(plot_trajectories(gt, preds), Figure)


def test_trajectory_plot_is_x_z_plane_with_equal_aspect():
    gt = _traj()
    fig = plot_trajectories(gt, {"a": _traj(scale=1.1)})
    ax = fig.axes[0]
    x, z = ax.lines[0].get_data()
    np.testing.assert_allclose(x, gt[:, 0, 3])
    np.testing.assert_allclose(z, gt[:, 2, 3])
    assert ax.get_aspect() == 1.0
    assert ax.get_xlabel().startswith("x") and ax.get_ylabel().startswith("z")


def test_rpe_plot_has_two_panels_with_velocity_twins():
    gt = _traj()
    fig = plot_rpe_over_time(gt, {"a": _traj(scale=1.1), "b": _traj(yaw_gain=0.9)}, dt=0.1)
    labels = sorted(ax.get_ylabel() for ax in fig.axes)
    assert len(fig.axes) == 4
    assert "GT linear velocity (m/s)" in labels and "GT angular velocity (deg/s)" in labels
    vel = [ax for ax in fig.axes if ax.get_ylabel() == "GT linear velocity (m/s)"][0]
    speed = vel.lines[0].get_ydata()
    assert speed.shape == (len(gt) - 1,)
    assert speed.mean() == pytest.approx(10.0, rel=1e-6)  # 1 m per 0.1 s frame


def test_boxplots_ignore_mean_and_nan():
    metrics = {k: dict(v, mean=_m(999.0, 999.0, 0, 0, 0)) for k, v in METRICS.items()}
    fig = plot_metric_boxplots(metrics)
    ax_t = fig.axes[0]
    points = [line.get_ydata() for line in ax_t.lines if line.get_gid() == "values"]
    assert [sorted(p) for p in points] == [[11.0, 15.0], [30.0]]
    assert all(999.0 not in line.get_ydata() for ax in fig.axes for line in ax.lines)


def _segment_inputs():
    """Two sequences (one 400 m long, one 60 m: shorter than the devkit's first segment)."""
    gt = {"09": _traj(400, scale=1.0), "10": _traj(60, scale=1.0)}
    trajectories = {
        "fusion": {s: _traj(len(g), scale=1.05) for s, g in gt.items()},
        "kiss_icp": {s: _traj(len(g), yaw_gain=1.1) for s, g in gt.items()},
    }
    return gt, trajectories


def test_segment_distributions_average_to_the_devkit_values():
    gt, trajectories = _segment_inputs()
    dists = segment_distributions(gt, trajectories, dof=3)
    for method, per_seq in trajectories.items():
        t_rel, r_rel = t_rel_r_rel(gt["09"], per_seq["09"], dof=3)
        seg_t, seg_r = dists["t_rel"][("09", method)], dists["r_rel"][("09", method)]
        assert seg_t.size > 10 and seg_t.std() > 0  # a distribution, not one value
        assert seg_t.mean() == pytest.approx(t_rel) and seg_r.mean() == pytest.approx(r_rel)
        assert dists["t_rel"][("10", method)].size == 0  # 60 m: no 100 m segment


def test_boxplots_show_per_segment_distributions_per_sequence_and_method(tmp_path):
    gt, trajectories = _segment_inputs()
    fig = plot_metric_boxplots({}, tmp_path / "boxplots.png", gt=gt, trajectories=trajectories)
    assert _is_png(tmp_path / "boxplots.png")
    assert fig is not None and len(fig.axes) == 2
    for ax in fig.axes:
        boxes = [p.get_gid() for p in ax.patches if (p.get_gid() or "").startswith("segments:")]
        assert sorted(boxes) == ["segments:fusion", "segments:kiss_icp"]  # 09 only; 10 is empty
        ticks = [t.get_text() for t in ax.get_xticklabels()]
        assert ticks == ["09", "10\n(no 100 m segment)"]
    assert fig.axes[0].get_ylabel() == "t_rel (%) per segment"
    assert "Per-segment" in fig._suptitle.get_text()
    assert isinstance(plot_segment_boxplots(gt, trajectories), Figure)


def test_trajectory_plot_draws_ground_truth_dashed_on_top():
    gt = _traj()
    ax = plot_trajectories(gt, {"kiss_icp": gt.copy(), "fusion": _traj(scale=1.1)}).axes[0]
    truth = next(line for line in ax.lines if line.get_label() == "ground truth")
    others = [line for line in ax.lines if line.get_label() in ("kiss_icp", "fusion")]
    assert truth.get_linestyle() != "-" and all(truth.zorder > o.zorder for o in others)


def test_rpe_plot_has_a_title(tmp_path):
    gt = _traj()
    fig = plot_rpe_over_time(gt, {"a": _traj(scale=1.1)}, tmp_path / "rpe_09.png")
    assert fig._suptitle.get_text().startswith("Sequence 09: Relative pose error per frame pair")
    fig = plot_rpe_over_time(gt, {"a": _traj(scale=1.1)}, title="mine")
    assert fig._suptitle.get_text() == "mine"


# ------------------------------------------------------------------------------ tables


def test_comparison_table_layout():
    df = comparison_table(METRICS)
    assert list(df.columns) == ["t_rel (%)", "r_rel (deg/100 m)", "ATE (m)", "RPE (m)", "RPE (deg)"]
    assert df.index.names == ["method", "sequence"]
    assert list(df.index) == [
        ("fusion", "09"),
        ("fusion", "10"),
        ("fusion", "mean"),
        ("deepvo", "09"),
        ("deepvo", "10"),
        ("deepvo", "mean"),
    ]
    assert df.loc[("fusion", "mean"), "t_rel (%)"] == pytest.approx(13.0)
    assert df.loc[("deepvo", "mean"), "t_rel (%)"] == pytest.approx(30.0)  # NaN left out


def test_markdown_marks_best_per_column_per_sequence():
    md = to_markdown(comparison_table(METRICS))
    rows = {
        tuple(c.strip() for c in line.strip("|").split("|")[:2]): line
        for line in md.splitlines()[2:]
    }
    cells = {k: [c.strip() for c in v.strip().strip("|").split("|")[2:]] for k, v in rows.items()}
    assert cells[("fusion", "09")] == [
        "**11.000**",
        "5.000",
        "**20.000**",
        "**0.060**",
        "**0.200**",
    ]
    assert cells[("deepvo", "09")] == ["30.000", "**4.000**", "40.000", "0.100", "0.300"]
    # sequence 10: deepvo t_rel is NaN, so fusion alone is not marked "best" against nothing
    assert cells[("deepvo", "10")] == ["n/a", "9.000", "30.000", "**0.050**", "0.310"]
    assert cells[("fusion", "10")][0] == "15.000"
    assert md.splitlines()[0].startswith("| method | sequence | t_rel (%)")
    assert "**" not in to_markdown(comparison_table(METRICS), best=None)


def test_write_comparison_table_atomically(tmp_path):
    md, csv = write_comparison_table(METRICS, tmp_path / "out", stem="table42")
    assert md.name == "table42.md" and csv.name == "table42.csv"
    assert md.read_text() == to_markdown(comparison_table(METRICS))
    back = pd.read_csv(csv, index_col=[0, 1], dtype={"sequence": str})
    pd.testing.assert_frame_equal(back, comparison_table(METRICS), check_index_type=False)
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["table42.csv", "table42.md"]


def test_robustness_table_clean_first_with_deltas(tmp_path):
    results = {
        "blur": {"09": _m(12.0, 5.0, 21.0, 0.07, 0.23), "10": _m(15.5, 6.0, 12.0, 0.07, 0.26)},
        "clean": METRICS["fusion"],
    }
    df = robustness_table(results)
    assert df.index.get_level_values("degradation")[0] == "clean"
    assert df.index.names == ["degradation", "sequence"]
    assert df.loc[("blur", "09"), "Δ RPE (m)"] == pytest.approx(0.01)
    assert df.loc[("blur", "mean"), "Δ t_rel (%)"] == pytest.approx(0.75)
    assert (df.xs("clean", level="degradation").filter(like="Δ") == 0).all().all()
    md, csv = write_robustness_table(results, tmp_path)
    text = md.read_text()
    assert "+0.010" in text and "**" not in text
    assert csv.is_file()
    with pytest.raises(ValueError, match="clean"):
        robustness_table({"blur": results["blur"]})
