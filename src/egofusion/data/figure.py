"""The network's three inputs for one frame, as in the dissertation's Fig. 3.3 (pre-crop).

Three stacked panels for frame t of any sequence in the KITTI layout (real or synthetic):
(a) the RGB image, (b) optical flow t -> t+1 in the Middlebury colour wheel
(``torchvision.utils.flow_to_image``) with the wheel drawn as its key, (c) the LiDAR scan projected onto the image, coloured by
depth with a colour bar. A sequence without ``velodyne/`` (KITTI's 03) says so in panel (c).

CLI: ``egofusion-figure --root DIR --sequence NN --frame I [--out fig.png] [--flow dis|farneback]``.
Uses matplotlib's object API with the Agg canvas, so it never needs a display.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from egofusion.data.depth import project_points
from egofusion.data.flow import FLOW_METHODS, FlowWeightsMissing, compute_flow
from egofusion.data.kitti import KittiFormatError, KittiSequence, open_sequence

__all__ = ["make_figure", "flow_to_rgb", "flow_wheel", "main"]


def flow_to_rgb(flow: np.ndarray) -> np.ndarray:
    """``(H, W, 2)`` flow to ``(H, W, 3)`` uint8 in the Middlebury colour wheel (torchvision)."""
    import torch
    from torchvision.utils import flow_to_image

    t = torch.from_numpy(np.ascontiguousarray(flow, dtype=np.float32)).permute(2, 0, 1)
    return flow_to_image(t).permute(1, 2, 0).numpy()


def flow_wheel(size: int = 101) -> np.ndarray:
    """The colour key of :func:`flow_to_rgb`: ``(size, size, 3)`` uint8, white outside the disc.

    The pixel at column c, row r shows the colour of a flow ``(c - centre, r - centre)`` in image
    coordinates (u right, v down, as ``imshow`` draws the flow panel); the rim is the largest
    flow, since ``flow_to_image`` scales by the maximum magnitude of its input.
    """
    c = (size - 1) / 2.0
    v, u = np.mgrid[0:size, 0:size].astype(np.float32) - c
    inside = np.hypot(u, v) <= c
    flow = np.stack([u, v], axis=-1) * inside[..., None]  # rim pixels set the scale
    rgb = flow_to_rgb(flow)
    rgb[~inside] = 255
    return rgb


def _flow_key(ax, max_px: float) -> None:
    """The colour wheel in the flow panel's right edge, with its scale below it."""
    key = ax.inset_axes((0.88, 0.27, 0.11, 0.70))  # axes fraction; the image is wide
    key.imshow(flow_wheel())
    key.set_aspect("equal")
    key.set_xticks([])
    key.set_yticks([])
    for spine in key.spines.values():
        spine.set_visible(False)
    arrow = {"arrowstyle": "->", "lw": 0.8, "color": "black"}
    for tip, label, at in (((0.97, 0.5), "u", (0.9, 0.6)), ((0.5, 0.03), "v", (0.58, 0.1))):
        key.annotate("", xy=tip, xytext=(0.5, 0.5), xycoords="axes fraction", arrowprops=arrow)
        key.text(*at, label, transform=key.transAxes, fontsize=6, ha="center", va="center")
    key.set_xlabel(
        f"hue: direction\nrim: {max_px:.1f} px", fontsize=6, labelpad=1,
        bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none", "pad": 1},
    )  # fmt: skip
    key.set_gid("flow_key")


def _lidar_panel(ax, fig, seq: KittiSequence, frame: int, rgb: np.ndarray) -> None:
    ax.imshow(rgb, alpha=0.55 if seq.has_velodyne else 0.35)
    if not seq.has_velodyne:
        ax.text(
            0.5,
            0.5,
            f"no LiDAR: sequence {seq.seq_id} has no velodyne/ folder",
            transform=ax.transAxes,
            ha="center",
            va="center",
            fontsize=11,
            bbox=dict(facecolor="white", alpha=0.85, edgecolor="none"),
        )
        return
    W, H = seq.image_size
    u, v, w = project_points(seq.scan(frame), seq.calib.P2, seq.calib.T_cam0_velo)
    keep = np.isfinite(u) & (w > 0.1)
    keep &= (u >= -0.5) & (u < W - 0.5) & (v >= -0.5) & (v < H - 0.5)
    u, v, w = u[keep], v[keep], w[keep]
    order = np.argsort(-w)  # far points first, so near ones are drawn on top
    if w.size == 0:
        ax.text(0.5, 0.5, "no LiDAR points inside the image", transform=ax.transAxes, ha="center")
        return
    # One marker about one image pixel wide, whatever the image size (size in points^2).
    pixel_pts = ax.get_window_extent().width * 72.0 / ax.figure.dpi / W
    sc = ax.scatter(
        u[order], v[order], c=w[order], s=max(0.5, (0.7 * pixel_pts) ** 2), cmap="turbo_r",
        vmin=0.0, vmax=float(np.percentile(w, 99)), linewidths=0,
    )  # fmt: skip
    ax.set_xlim(-0.5, W - 0.5)
    ax.set_ylim(H - 0.5, -0.5)
    cb = fig.colorbar(sc, ax=ax, location="bottom", fraction=0.08, pad=0.03, aspect=50)
    cb.set_label(f"depth along the camera axis (m), {w.size} points")


def make_figure(
    root: str | Path,
    sequence: str | int,
    frame: int,
    out_path: str | Path,
    flow_method: str = "dis",
    preset: str = "medium",
    raft_weights: str | None = None,
) -> Path:
    """Write the Fig. 3.3 panels for ``frame`` (flow to ``frame + 1``) to ``out_path``; returns it."""
    from matplotlib.figure import Figure

    seq = open_sequence(root, sequence, require_poses=False)
    n = len(seq)
    if not 0 <= frame < n - 1:
        raise ValueError(
            f"frame {frame} out of range for sequence {seq.seq_id}: flow t -> t+1 needs "
            f"0 <= frame <= {n - 2}"
        )
    rgb, rgb_next = seq.image(frame), seq.image(frame + 1)
    flow = compute_flow(rgb, rgb_next, method=flow_method, preset=preset, raft_weights=raft_weights)
    mag = np.linalg.norm(flow, axis=2)

    W, H = seq.image_size
    width_in = 10.0
    fig = Figure(figsize=(width_in, 3 * width_in * H / W + 2.2), layout="constrained")
    axes = fig.subplots(3, 1)
    axes[0].imshow(rgb)
    axes[0].set_title("(a) RGB image (image_2)")
    axes[1].imshow(flow_to_rgb(flow))
    label = f"{flow_method} {preset}" if flow_method == "dis" else flow_method
    axes[1].set_title(f"(b) optical flow t -> t+1 ({label}; max {mag.max():.1f} px)")
    _flow_key(axes[1], float(mag.max()))
    _lidar_panel(axes[2], fig, seq, frame, rgb)
    axes[2].set_title("(c) LiDAR depth projected onto the image")
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f"{Path(root).name or root}  sequence {seq.seq_id}  frame {frame}  ({W}x{H})")

    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_path, dpi=150)
    return out_path


def main(argv: list[str] | None = None) -> int:
    """``egofusion-figure``: write Fig. 3.3 for one frame; returns the exit status."""
    parser = argparse.ArgumentParser(
        prog="egofusion-figure",
        description="Fig. 3.3 of the dissertation (RGB, optical flow, LiDAR depth) for one frame "
        "of a dataset in the KITTI odometry layout.",
    )
    parser.add_argument("--root", required=True, help="dataset root holding sequences/ (data.root)")
    parser.add_argument("--sequence", required=True, help="two-digit sequence id, e.g. 00")
    parser.add_argument("--frame", type=int, default=0, help="frame t (flow goes to t+1)")
    parser.add_argument("--out", default=None, help="output PNG (default fig3_3_<NN>_<frame>.png)")
    parser.add_argument("--flow", default="dis", choices=FLOW_METHODS, help="flow method")
    parser.add_argument("--preset", default="medium", help="DIS preset: ultrafast|fast|medium")
    parser.add_argument("--raft-weights", default=None, help="RAFT state dict (local file)")
    args = parser.parse_args(argv)
    out = args.out or f"fig3_3_{args.sequence}_{args.frame:06d}.png"
    try:
        path = make_figure(
            args.root, args.sequence, args.frame, out, args.flow, args.preset, args.raft_weights
        )
    except (KittiFormatError, FlowWeightsMissing, ValueError) as exc:
        print(f"egofusion-figure: error: {exc}", file=sys.stderr)
        return 2
    print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
