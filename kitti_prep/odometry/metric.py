"""The KITTI odometry metric (devkit rule) plus ATE and RPE, as kitti-odom-eval computes them.

Devkit rule (docs/kitti_formats.md §5.2): path length from the ground truth; segments start every
``step`` frames (10 in the devkit) and have lengths 100..800 m; a segment ends at the first frame
whose distance exceeds the start's by more than the length; per segment the pose error is
``E = inv(inv(P_f) P_l) @ inv(G_f) G_l``; translation error ``|t(E)| / L`` and rotation error
``angle(E) / L``; the score is the plain mean over all segments. Short sequences use the same rule
with short lengths (e.g. 5..50 m) starting at every frame.

ATE is the RMSE of the camera positions, RPE the mean error of consecutive relative motions,
both after both trajectories are expressed relative to their first evaluated frame and after the
optional alignment (``None``, ``"scale"``, ``"scale_7dof"``, ``"6dof"``, ``"7dof"``), exactly as
kitti-odom-eval (Huangying Zhan, MIT) does, so its published figures are reproduced.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from kitti_prep.errors import ConfigError, ShapeError
from kitti_prep.geometry.se3 import rotation_angle

# The devkit and kitti-odom-eval use a general matrix inverse, not the rigid one: pose files hold
# rotations rounded to a few digits, and for the tiny per-frame rotation errors of RPE
# arccos(trace) is sensitive to that non-orthogonality, so the published figures need it.
_inv = np.linalg.inv

DEVKIT_LENGTHS = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)
"""Segment lengths of the official KITTI odometry evaluation, metres."""
DEVKIT_STEP = 10
"""First frames of the official segments: every 10th frame (one second at 10 Hz)."""
SHORT_LENGTHS = (5.0, 10.0, 20.0, 30.0, 40.0, 50.0)
"""Segment lengths for short sequences (e.g. 51 frames of seq 06), metres."""
SHORT_STEP = 1
ALIGN_MODES = (None, "scale", "scale_7dof", "6dof", "7dof")
"""Alignments of kitti-odom-eval. ``None`` is the official metric."""


@dataclass(frozen=True)
class OdometryMetrics:
    """Odometry errors of one estimated trajectory against its ground truth.

    Attributes:
        t_err_pct: mean translation error over the segments, percent of the segment length.
        r_err_deg_per_m: mean rotation error over the segments, degrees per metre.
        r_err_deg_per_100m: the same in degrees per 100 m (what most papers print).
        ate_m: absolute trajectory error, RMSE of positions, metres.
        rpe_m: mean translation error of consecutive relative motions, metres.
        rpe_deg: mean rotation error of consecutive relative motions, degrees.
        n_segments: number of segments that entered the mean (0: sequence too short; then the
            two segment errors are NaN).
        lengths: the segment lengths used, metres.
        step: frames between the first frames of segments.
        align: the alignment mode.
        path_length_m: total ground-truth path length, metres.
    """

    t_err_pct: float
    r_err_deg_per_m: float
    r_err_deg_per_100m: float
    ate_m: float
    rpe_m: float
    rpe_deg: float
    n_segments: int
    lengths: tuple[float, ...]
    step: int
    align: str | None
    path_length_m: float
    per_length: dict[float, tuple[float, float, int]] = field(default_factory=dict)

    def as_dict(self) -> dict:
        """Plain JSON-ready dict (per-length entries keyed by the length as a string)."""
        d = asdict(self)
        d["lengths"] = list(self.lengths)
        d["per_length"] = {f"{k:g}": {"t_err_pct": v[0], "r_err_deg_per_100m": v[1], "n": v[2]}
                           for k, v in self.per_length.items()}
        return d


def _check_poses(poses: np.ndarray, name: str) -> np.ndarray:
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4) or len(poses) == 0:
        raise ShapeError(f"{name} must have shape (N, 4, 4) with N >= 1, got {poses.shape}")
    return poses


def trajectory_distances(poses: np.ndarray) -> np.ndarray:
    """Cumulative path length of a trajectory.

    Args:
        poses: ``T_world_cam``, shape (N, 4, 4).

    Returns:
        Distance travelled up to each frame, shape (N,), float64, metres; the first is 0.
    """
    poses = _check_poses(poses, "poses")
    steps = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def short_rule_for(path_length_m: float) -> tuple[tuple[float, ...], int]:
    """Pick the segment rule for a trajectory of a given length.

    Args:
        path_length_m: ground-truth path length, metres.

    Returns:
        ``(lengths, step)``: the devkit rule when the path is longer than 100 m (at least one
        devkit segment fits), else :data:`SHORT_LENGTHS` with a step of 1 frame.
    """
    if path_length_m > DEVKIT_LENGTHS[0]:
        return DEVKIT_LENGTHS, DEVKIT_STEP
    return SHORT_LENGTHS, SHORT_STEP


def _check_rule(lengths, step) -> tuple[tuple[float, ...], int]:
    lengths = tuple(float(x) for x in lengths)
    if not lengths or min(lengths) <= 0:
        raise ConfigError(f"segment lengths must be positive metres, got {lengths!r}")
    if int(step) != step or step < 1:
        raise ConfigError(f"segment step must be a positive number of frames, got {step!r}")
    return lengths, int(step)


def segment_errors(gt: np.ndarray, est: np.ndarray, *, lengths=DEVKIT_LENGTHS, step: int = DEVKIT_STEP,
                   frame_ids: np.ndarray | None = None) -> np.ndarray:
    """Per-segment errors by the devkit rule.

    Args:
        gt: ground-truth ``T_world_cam`` of every frame, shape (N, 4, 4).
        est: estimated poses, shape (M, 4, 4); row k belongs to frame ``frame_ids[k]``
            (``0..N-1`` when ``frame_ids`` is None, then M must equal N).
        lengths: segment lengths, metres.
        step: frames between segment starts.
        frame_ids: frame index of each row of ``est``, increasing, shape (M,), or None.

    Returns:
        Array (S, 5) float64, one row per segment: first frame, rotation error per metre (rad/m),
        translation error per metre (m/m), length (m), speed (m/s at 10 Hz).

    Raises:
        ShapeError: wrong shapes, or counts that differ without ``frame_ids``.
        ConfigError: non-positive lengths or step.
    """
    gt = _check_poses(gt, "gt")
    est = _check_poses(est, "est")
    lengths, step = _check_rule(lengths, step)
    ids = _frame_ids(gt, est, frame_ids)
    row_of = np.full(len(gt), -1, np.int64)
    row_of[ids] = np.arange(len(ids))
    dist = trajectory_distances(gt)
    out = []
    for first in range(0, len(gt), step):
        if row_of[first] < 0:
            continue
        for length in lengths:
            # first j >= first with dist[j] > dist[first] + length (strict)
            last = int(np.searchsorted(dist, dist[first] + length, side="right"))
            if last >= len(gt) or row_of[last] < 0:
                continue
            d_gt = _inv(gt[first]) @ gt[last]
            d_est = _inv(est[row_of[first]]) @ est[row_of[last]]
            err = _inv(d_est) @ d_gt
            r = float(rotation_angle(err))
            t = float(np.linalg.norm(err[:3, 3]))
            speed = length / (0.1 * (last - first + 1))
            out.append((first, r / length, t / length, length, speed))
    return np.asarray(out, dtype=np.float64).reshape(-1, 5)


def _frame_ids(gt: np.ndarray, est: np.ndarray, frame_ids) -> np.ndarray:
    if frame_ids is None:
        if len(est) != len(gt):
            raise ShapeError(f"the estimate has {len(est)} poses but the ground truth {len(gt)}; "
                             "pass frame_ids to evaluate a subset")
        return np.arange(len(gt))
    ids = np.asarray(frame_ids, dtype=np.int64)
    if ids.shape != (len(est),):
        raise ShapeError(f"frame_ids must have shape ({len(est)},), got {ids.shape}")
    if len(ids) and (ids.min() < 0 or ids.max() >= len(gt) or np.any(np.diff(ids) <= 0)):
        raise ShapeError(f"frame_ids must increase inside 0..{len(gt) - 1}, got "
                         f"{ids.min()}..{ids.max()}")
    return ids


def umeyama(x: np.ndarray, y: np.ndarray, with_scale: bool) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares similarity ``y ~ c R x + t`` (Umeyama 1991).

    Args:
        x, y: corresponding points, shape (N, 3).
        with_scale: also estimate the scale ``c`` (else 1).

    Returns:
        ``(R (3, 3), t (3,), c)``.
    """
    mx, my = x.mean(0), y.mean(0)
    xc, yc = x - mx, y - my
    var_x = np.sum(xc ** 2) / len(x)
    cov = yc.T @ xc / len(x)
    U, d, Vt = np.linalg.svd(cov)
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1
    R = U @ S @ Vt
    c = float(np.trace(np.diag(d) @ S) / var_x) if with_scale else 1.0
    return R, my - c * R @ mx, c


def align_trajectory(gt: np.ndarray, est: np.ndarray, mode: str | None) -> np.ndarray:
    """Align an estimate to the ground truth as kitti-odom-eval does.

    Args:
        gt, est: poses of the same frames, shape (M, 4, 4), both relative to their first frame.
        mode: ``None`` (unchanged), ``"scale"`` (least-squares scale of positions),
            ``"scale_7dof"`` (only the scale of a 7-DoF Umeyama fit), ``"6dof"`` (rigid Umeyama),
            ``"7dof"`` (similarity Umeyama).

    Returns:
        Aligned poses, shape (M, 4, 4), float64 (a new array).

    Raises:
        ConfigError: unknown mode.
    """
    if mode not in ALIGN_MODES:
        raise ConfigError(f"unknown alignment {mode!r}; valid: {', '.join(str(m) for m in ALIGN_MODES)}")
    est = np.array(est, dtype=np.float64)
    if mode is None:
        return est
    if mode == "scale":
        p, q = est[:, :3, 3], gt[:, :3, 3]
        est[:, :3, 3] *= np.sum(p * q) / np.sum(p * p)
        return est
    R, t, c = umeyama(est[:, :3, 3], gt[:, :3, 3], with_scale=mode != "6dof")
    est[:, :3, 3] *= c
    if mode in ("6dof", "7dof"):
        A = np.eye(4)
        A[:3, :3], A[:3, 3] = R, t
        est = A @ est
    return est


def evaluate_trajectory(gt: np.ndarray, est: np.ndarray, *, lengths=DEVKIT_LENGTHS,
                        step: int = DEVKIT_STEP, align: str | None = None,
                        frame_ids: np.ndarray | None = None) -> OdometryMetrics:
    """KITTI odometry errors, ATE and RPE of an estimated trajectory.

    Both trajectories are first expressed relative to the first estimated frame, then the
    estimate is aligned (``align``), then the segment errors, ATE and RPE are computed, as in
    kitti-odom-eval (``align=None`` is the official KITTI metric).

    Args:
        gt: ground-truth ``T_world_cam`` of every frame of the sequence, shape (N, 4, 4).
        est: estimated ``T_world_cam``, shape (M, 4, 4), row k for frame ``frame_ids[k]``.
        lengths: segment lengths, metres (devkit: 100..800).
        step: frames between segment starts (devkit: 10).
        align: one of :data:`ALIGN_MODES`.
        frame_ids: frame index of each estimated pose (None: all N frames, M == N).

    Returns:
        The errors; segment errors are NaN when no segment fits (``n_segments == 0``).

    Raises:
        ShapeError: wrong shapes or counts.
        ConfigError: bad lengths, step or alignment.
    """
    gt = _check_poses(gt, "gt")
    est = _check_poses(est, "est")
    lengths, step = _check_rule(lengths, step)
    if align not in ALIGN_MODES:
        raise ConfigError(f"unknown alignment {align!r}; valid: {', '.join(str(m) for m in ALIGN_MODES)}")
    ids = _frame_ids(gt, est, frame_ids)
    gt_rel = _inv(gt[ids[0]]) @ gt
    est_rel = _inv(est[0]) @ est
    est_rel = align_trajectory(gt_rel[ids], est_rel, align)

    seg = segment_errors(gt_rel, est_rel, lengths=lengths, step=step, frame_ids=ids)
    to_deg = 180.0 / np.pi
    if len(seg):
        t_err, r_err = float(seg[:, 2].mean()), float(seg[:, 1].mean())
    else:
        t_err = r_err = float("nan")
    per_length = {}
    for L in lengths:
        m = np.abs(seg[:, 3] - L) < 1e-9
        if m.any():
            per_length[L] = (100 * float(seg[m, 2].mean()), 100 * to_deg * float(seg[m, 1].mean()),
                             int(m.sum()))

    g = gt_rel[ids]
    ate = float(np.sqrt(np.mean(np.sum((g[:, :3, 3] - est_rel[:, :3, 3]) ** 2, axis=1))))
    consecutive = np.nonzero(np.diff(ids) == 1)[0]
    if len(consecutive):
        gt_step = _inv(g[consecutive]) @ g[consecutive + 1]
        est_step = _inv(est_rel[consecutive]) @ est_rel[consecutive + 1]
        rel = _inv(gt_step) @ est_step
        rpe_m = float(np.linalg.norm(rel[:, :3, 3], axis=1).mean())
        rpe_deg = float(rotation_angle(rel).mean() * to_deg)
    else:
        rpe_m = rpe_deg = float("nan")
    return OdometryMetrics(
        t_err_pct=100.0 * t_err, r_err_deg_per_m=r_err * to_deg, r_err_deg_per_100m=100.0 * r_err * to_deg,
        ate_m=ate, rpe_m=rpe_m, rpe_deg=rpe_deg, n_segments=int(len(seg)), lengths=lengths, step=step,
        align=align, path_length_m=float(trajectory_distances(gt)[-1]), per_length=per_length)
