"""A VO trajectory seen from above, against ground truth, with the per-pair quality underneath."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from kitti_prep.errors import ShapeError


def _check_poses(poses, name: str) -> np.ndarray:
    poses = np.asarray(poses, np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4) or len(poses) < 1:
        raise ShapeError(f"{name} must have shape (N, 4, 4), got {poses.shape}")
    return poses


def write_trajectory_plot(path: str | os.PathLike, poses: np.ndarray, gt: np.ndarray | None,
                          motions, *, title: str = "") -> Path:
    """Draw the trajectory top-down (x right, z forward) and the VO quality per frame.

    With ground truth, the estimate is coloured by its position error (metres) at each frame, as
    evo's ``--plot_mode xz`` with an APE colour map; GT is the dashed grey line. Underneath, per
    frame: inliers, reprojection RMSE (px) and the frames whose pair was flagged not ok.

    Args:
        path: PNG to write.
        poses: estimated ``T_world_cam`` of the left camera, shape (N, 4, 4), first = identity.
        gt: ground-truth ``T_world_cam`` (N, 4, 4), or None; it is re-expressed relative to its
            first pose, the world frame of ``poses``.
        motions: N :class:`~kitti_prep.sample.PairMotion` (or None for the first frame / after a
            restart), the motion of each frame from the previous one.
        title: figure title (e.g. the sequence).

    Returns:
        ``path``, written atomically.

    Raises:
        ShapeError: wrong shapes or lengths.
        PlotDependencyError: matplotlib is missing.
    """
    from kitti_prep.plots.figure import pyplot, save_png

    poses, gt, motions = _check_inputs(poses, gt, motions)
    plt = pyplot()
    fig = plt.figure(figsize=(10, 11), constrained_layout=True)
    grid = fig.add_gridspec(4, 1, height_ratios=[5, 1, 1, 0.45])
    _draw_top_view(plt, fig, fig.add_subplot(grid[0]), poses[:, :3, 3],
                   None if gt is None else gt[:, :3, 3], title)
    _draw_quality(fig, grid, motions)
    return save_png(fig, path)


def _check_inputs(poses, gt, motions) -> tuple[np.ndarray, np.ndarray | None, list]:
    """Check the plot's inputs and put the ground truth in the estimate's world frame.

    Args:
        poses: estimated ``T_world_cam``, shape (N, 4, 4).
        gt: ground-truth ``T_world_cam``, shape (N, 4, 4), or None.
        motions: N pair motions (or None entries), any iterable.

    Returns:
        ``(poses, gt, motions)``: poses (N, 4, 4) float64; gt (N, 4, 4) float64 relative to its
        first pose (``inv(gt[0]) @ gt``), or None; motions as a list.

    Raises:
        ShapeError: wrong shapes, or lengths that differ from the estimate's.
    """
    poses = _check_poses(poses, "poses")
    motions = list(motions)
    if len(motions) != len(poses):
        raise ShapeError(f"{len(motions)} motions for {len(poses)} poses; give one per frame")
    if gt is not None:
        gt = _check_poses(gt, "gt")
        if len(gt) != len(poses):
            raise ShapeError(f"gt has {len(gt)} poses, the estimate {len(poses)}")
        gt = np.linalg.inv(gt[0]) @ gt
    return poses, gt, motions


def _draw_top_view(plt, fig, ax, est: np.ndarray, ref: np.ndarray | None, title: str) -> None:
    """Draw the trajectory seen from above (x right, z forward) on ``ax``.

    Args:
        plt: the ``matplotlib.pyplot`` module.
        fig: the figure, for the colour bar.
        ax: the axes to draw on.
        est: estimated camera positions, shape (N, 3), metres in the world frame.
        ref: ground-truth camera positions in the same frame, shape (N, 3), or None.
        title: the figure title, followed by the frame count (and the errors with ``ref``).
    """
    if ref is not None:
        _draw_against_gt(plt, fig, ax, est, ref, title)
    else:
        ax.plot(est[:, 0], est[:, 2], color="C0", linewidth=2.0, label="estimate")
        ax.set_title(f"{title}  {len(est)} frames (no ground truth)".strip())
    ax.plot(est[0, 0], est[0, 2], "o", color="green", markersize=8, label="start")
    ax.plot(est[-1, 0], est[-1, 2], "s", color="black", markersize=7, label="end")
    ax.set_xlabel("x (m, right)")
    ax.set_ylabel("z (m, forward)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")


def _draw_against_gt(plt, fig, ax, est: np.ndarray, ref: np.ndarray, title: str) -> None:
    """Draw GT dashed grey and the estimate coloured by its position error, with a colour bar.

    Args:
        plt: the ``matplotlib.pyplot`` module.
        fig: the figure, for the colour bar.
        ax: the axes to draw on.
        est: estimated camera positions, shape (N, 3), metres.
        ref: ground-truth camera positions, shape (N, 3), metres, in the frame of ``est``.
        title: the figure title, followed by frames, distance travelled and errors (metres).
    """
    from matplotlib.collections import LineCollection

    err = np.linalg.norm(est - ref, axis=1)
    ax.plot(ref[:, 0], ref[:, 2], "--", color="0.45", linewidth=1.5, label="ground truth")
    pts = est[:, [0, 2]].reshape(-1, 1, 2)
    segs = np.concatenate([pts[:-1], pts[1:]], axis=1)
    lc = LineCollection(segs, cmap="plasma", linewidth=2.5)
    lc.set_array(0.5 * (err[:-1] + err[1:]) if len(err) > 1 else err)
    ax.add_collection(lc)
    ax.plot([], [], color=plt.get_cmap("plasma")(0.6), linewidth=2.5, label="estimate")
    fig.colorbar(lc, ax=ax, label="position error (m)", shrink=0.8)
    travelled = float(np.sum(np.linalg.norm(np.diff(ref, axis=0), axis=1)))
    ax.set_title(f"{title}  {len(est)} frames, {travelled:.1f} m; final error {err[-1]:.2f} m, "
                 f"max {err.max():.2f} m".strip())


def _draw_quality(fig, grid, motions: list) -> None:
    """Draw the per-frame VO quality in rows 1 to 3 of ``grid``: inliers, RMSE, not-ok flags.

    Args:
        fig: the figure.
        grid: its (4, 1) grid spec; row 0 holds the top view.
        motions: N :class:`~kitti_prep.sample.PairMotion` or None (no pair: a gap in the
            curves, not flagged), frame i's motion from frame i-1.
    """
    frames = np.arange(len(motions))
    inliers = np.array([m.inliers if m is not None else np.nan for m in motions], float)
    rmse = np.array([m.rmse if m is not None else np.nan for m in motions], float)
    bad = np.array([m is not None and not m.ok for m in motions])
    ax_in = fig.add_subplot(grid[1])
    ax_in.plot(frames, inliers, color="C2", linewidth=1.2)
    ax_in.set_ylabel("inliers")
    ax_in.grid(True, alpha=0.3)
    ax_rm = fig.add_subplot(grid[2], sharex=ax_in)
    ax_rm.plot(frames, rmse, color="C1", linewidth=1.2)
    ax_rm.set_ylabel("RMSE (px)")
    ax_rm.grid(True, alpha=0.3)
    ax_ok = fig.add_subplot(grid[3], sharex=ax_in)
    ax_ok.scatter(frames[~bad], np.zeros((~bad).sum()), marker="|", color="C2", s=60)
    ax_ok.scatter(frames[bad], np.zeros(bad.sum()), marker="|", color="red", s=160, linewidths=2)
    ax_ok.set_yticks([])
    ax_ok.set_ylabel("ok", rotation=0, ha="right", va="center")
    ax_ok.set_xlabel(f"frame ({int(bad.sum())} of {max(len(motions) - 1, 0)} pairs flagged not ok, "
                     "red)")
    for a in (ax_in, ax_rm):
        a.tick_params(labelbottom=False)
