"""Relative pose of a rectified stereo rig from stereo correspondences in two frames.

Model (libviso2's, learnt from its ``viso_stereo`` design, re-derived here): a point seen at
``(u_l, v_l)`` in the left image and ``u_r`` in the right image of the previous frame is
triangulated from its disparity ``d = u_l - u_r``; the motion ``T_next_prev = [R | t]`` maps it into
the current frame, where it must reproject onto its observations in BOTH the left and the right
image (4 residuals per point). RANSAC draws minimal sets of 3 points and solves each by a few
Gauss-Newton steps from the predicted motion (all hypotheses at once, vectorised); the winner is
refined over its inliers with libviso2's weighting (points near the image centre column count more),
then optionally by a two-view stereo bundle adjustment that also re-estimates every inlier's 3D
point from all four observations (the maximum-likelihood estimate for pixel noise).

Conventions: camera frame x right, y down, z forward, metres; pixels (u, v) = (column, row);
the right camera sits at ``x = +baseline`` in the left camera's frame (KITTI P1 has
``P1[0, 3] = -fx * baseline``). Updates are left-multiplicative, ``T <- exp(delta) @ T`` with
``delta = (omega, tau)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Camera:
    """Rectified stereo intrinsics: focal lengths and principal point (pixels), baseline (m)."""

    fx: float
    fy: float
    cx: float
    cy: float
    baseline: float

    @classmethod
    def from_K(cls, K: np.ndarray, baseline: float) -> "Camera":
        K = np.asarray(K, dtype=np.float64)
        return cls(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), float(baseline))


def triangulate(cam: Camera, left: np.ndarray, right_u: np.ndarray) -> np.ndarray:
    """3D points from rectified stereo matches.

    Args:
        cam: stereo intrinsics.
        left: left pixels (u, v), shape (N, 2).
        right_u: right-image column of each match, shape (N,); disparity ``u_l - u_r`` > 0.

    Returns:
        Points in the left camera frame, shape (N, 3), float64, metres.
    """
    d = left[:, 0] - right_u
    z = cam.fx * cam.baseline / d
    x = (left[:, 0] - cam.cx) * z / cam.fx
    y = (left[:, 1] - cam.cy) * z / cam.fy
    return np.stack([x, y, z], axis=1)


def skew(w: np.ndarray) -> np.ndarray:
    """Cross-product matrices ``[w]x``, shape (..., 3, 3) from (..., 3)."""
    z = np.zeros(w.shape[:-1])
    return np.stack([np.stack([z, -w[..., 2], w[..., 1]], -1),
                     np.stack([w[..., 2], z, -w[..., 0]], -1),
                     np.stack([-w[..., 1], w[..., 0], z], -1)], -2)


def exp_so3(w: np.ndarray) -> np.ndarray:
    """Rodrigues: rotation matrices from rotation vectors, (..., 3) -> (..., 3, 3)."""
    theta = np.linalg.norm(w, axis=-1)[..., None, None]
    K = skew(w)
    small = theta < 1e-8
    th = np.where(small, 1.0, theta)
    a = np.where(small, 1.0, np.sin(th) / th)
    b = np.where(small, 0.5, (1.0 - np.cos(th)) / th ** 2)
    return np.eye(3) + a * K + b * (K @ K)


def _apply_update(R: np.ndarray, t: np.ndarray, delta: np.ndarray):
    dR = exp_so3(delta[..., :3])
    return dR @ R, np.einsum("...ij,...j->...i", dR, t) + delta[..., 3:]


def stereo_residuals(cam: Camera, R: np.ndarray, t: np.ndarray, X: np.ndarray, obs: np.ndarray,
                     with_jacobian: bool = True):
    """Residuals of points moved by ``[R | t]`` against left/right observations, and Jacobians.

    Args:
        cam: stereo intrinsics.
        R, t: motion(s), shapes (..., 3, 3) and (..., 3); broadcast against the points.
        X: points in the previous camera, shape (..., N, 3).
        obs: observations ``(u_l, v_l, u_r, v_r)`` in the current frame, shape (..., N, 4).
        with_jacobian: also return the Jacobians w.r.t. ``delta``.

    Returns:
        ``(r, J, P)``: residuals predicted - observed, shape (..., N, 4); Jacobians (..., N, 4, 6)
        (None when not asked); the moved points P (..., N, 3).
    """
    P = X @ np.swapaxes(R, -1, -2) + t[..., None, :]
    x, y, z = P[..., 0], P[..., 1], P[..., 2]
    iz = 1.0 / np.where(np.abs(z) < 1e-9, 1e-9, z)
    xr = x - cam.baseline
    fx, fy = cam.fx, cam.fy
    xz, yz, xrz = x * iz, y * iz, xr * iz
    r = np.empty(P.shape[:-1] + (4,))
    r[..., 0] = fx * xz + cam.cx - obs[..., 0]
    r[..., 1] = fy * yz + cam.cy - obs[..., 1]
    r[..., 2] = fx * xrz + cam.cx - obs[..., 2]
    r[..., 3] = fy * yz + cam.cy - obs[..., 3]
    if not with_jacobian:
        return r, None, P
    # d(pred)/d(delta) with dP = -[P]x d(omega) + d(tau), written out per row
    J = np.empty(P.shape[:-1] + (4, 6))
    J[..., 0, 0] = -fx * xz * yz
    J[..., 0, 1] = fx * (1.0 + xz * xz)
    J[..., 0, 2] = -fx * yz
    J[..., 0, 3] = fx * iz
    J[..., 0, 4] = 0.0
    J[..., 0, 5] = -fx * xz * iz
    J[..., 1, 0] = -fy * (1.0 + yz * yz)
    J[..., 1, 1] = fy * xz * yz
    J[..., 1, 2] = fy * xz
    J[..., 1, 3] = 0.0
    J[..., 1, 4] = fy * iz
    J[..., 1, 5] = -fy * yz * iz
    J[..., 2, 0] = -fx * xrz * yz
    J[..., 2, 1] = fx * (1.0 + xrz * xz)
    J[..., 2, 2] = -fx * yz
    J[..., 2, 3] = fx * iz
    J[..., 2, 4] = 0.0
    J[..., 2, 5] = -fx * xrz * iz
    J[..., 3, :] = J[..., 1, :]
    return r, J, P


def gauss_newton(cam: Camera, R: np.ndarray, t: np.ndarray, X: np.ndarray, obs: np.ndarray,
                 weights: np.ndarray | None = None, iterations: int = 10, damping: float = 1e-6,
                 tol: float = 1e-10):
    """Weighted Gauss-Newton on the stereo reprojection error, batched over hypotheses.

    Args:
        cam: stereo intrinsics.
        R, t: initial motions, (H, 3, 3) and (H, 3) (or unbatched (3, 3), (3,)).
        X: points, (H, N, 3) or (N, 3).
        obs: observations ``(u_l, v_l, u_r, v_r)``, (H, N, 4) or (N, 4).
        weights: per-point weights, (H, N) or (N,), or None.
        iterations: at most this many steps.
        damping: Levenberg-style diagonal term relative to the diagonal.
        tol: stop when every update is smaller than this (norm).

    Returns:
        ``(R, t)`` refined, same shapes as given.
    """
    R, t = np.array(R, dtype=np.float64), np.array(t, dtype=np.float64)
    for _ in range(iterations):
        r, J, _ = stereo_residuals(cam, R, t, X, obs)
        if weights is not None:
            w = np.sqrt(weights)[..., None]
            r = r * w
            J = J * w[..., None]
        Jf = J.reshape(J.shape[:-3] + (-1, 6))
        rf = r.reshape(r.shape[:-2] + (-1, 1))
        Jt = np.swapaxes(Jf, -1, -2)
        H = Jt @ Jf
        g = (Jt @ rf)[..., 0]
        diag = np.einsum("...ii->...i", H)
        H = H + damping * (diag[..., None] * np.eye(6) + 1e-9 * np.eye(6))
        try:
            delta = -np.linalg.solve(H, g[..., None])[..., 0]
        except np.linalg.LinAlgError:
            break
        delta = np.where(np.isfinite(delta), delta, 0.0)
        R, t = _apply_update(R, t, delta)
        if np.all(np.linalg.norm(delta, axis=-1) < tol):
            break
    return R, t


def inlier_mask(cam: Camera, R, t, X, obs, threshold: float) -> np.ndarray:
    """Points whose 4-residual norm is below ``threshold`` pixels (and in front), shape (..., N)."""
    r, _, P = stereo_residuals(cam, R, t, X, obs, with_jacobian=False)
    return (np.einsum("...k,...k->...", r, r) < threshold ** 2) & (P[..., 2] > 0)


def ransac_pose(cam: Camera, X: np.ndarray, obs: np.ndarray, R0: np.ndarray, t0: np.ndarray,
                rng: np.random.Generator, iterations: int = 100, threshold: float = 2.0,
                gn_steps: int = 6, batch: int = 25, confidence: float = 0.999):
    """RANSAC over minimal 3-point stereo sets, hypotheses solved in vectorised batches.

    Each hypothesis starts at the predicted motion and takes ``gn_steps`` Gauss-Newton steps on
    its 3 points (left and right residuals). Batches of ``batch`` hypotheses are drawn until
    ``iterations`` are spent or the usual bound ``log(1 - confidence) / log(1 - w^3)`` (w: the
    best inlier ratio so far) is reached.

    Args:
        cam: stereo intrinsics.
        X: points in the previous camera, (N, 3), N >= 3.
        obs: observations in the current frame ``(u_l, v_l, u_r, v_r)``, (N, 4).
        R0, t0: the predicted motion every hypothesis starts from (also scored itself).
        rng: the random generator (determinism: a seeded ``numpy.random.Generator``).
        iterations: at most this many hypotheses.
        threshold: inlier threshold on the 4-residual norm, pixels.
        gn_steps: Gauss-Newton steps per hypothesis.
        batch: hypotheses per vectorised batch.
        confidence: stop once a better hypothesis is this unlikely to be missed.

    Returns:
        ``(R, t, inliers)`` of the hypothesis with the most inliers (ties: the first);
        ``inliers`` is a bool mask (N,).
    """
    n = len(X)
    best = (np.asarray(R0, np.float64), np.asarray(t0, np.float64))
    best_mask = inlier_mask(cam, best[0], best[1], X, obs, threshold)
    best_count = int(best_mask.sum())
    done = 0
    while done < iterations:
        m = min(batch, iterations - done)
        idx = np.argpartition(rng.random((m, n)), 3, axis=1)[:, :3] if n > 3 else np.tile(np.arange(n), (m, 1))
        R = np.broadcast_to(np.asarray(R0, np.float64), (m, 3, 3)).copy()
        t = np.broadcast_to(np.asarray(t0, np.float64), (m, 3)).copy()
        R, t = gauss_newton(cam, R, t, X[idx], obs[idx], iterations=gn_steps, damping=1e-4)
        finite = np.all(np.isfinite(R), axis=(1, 2)) & np.all(np.isfinite(t), axis=1)
        R[~finite], t[~finite] = np.eye(3), 0.0
        masks = inlier_mask(cam, R, t, X[None], obs[None], threshold)
        counts = masks.sum(1)
        counts[~finite] = -1
        k = int(np.argmax(counts))
        if counts[k] > best_count:
            best, best_mask, best_count = (R[k], t[k]), masks[k], int(counts[k])
        done += m
        w = best_count / max(n, 1)
        if w >= 1.0:
            break
        if w > 0:
            needed = np.log(1.0 - confidence) / np.log(max(1.0 - w ** 3, 1e-12))
            if done >= needed:
                break
    return best[0], best[1], best_mask


@dataclass(frozen=True)
class BAResult:
    """Output of :func:`refine_pose_ba`.

    Attributes:
        R, t: the refined motion ``T_next_prev`` (3, 3), (3,).
        X: the refined points in the previous camera, (N, 3), metres.
        offset: estimated right-image column offset increment, pixels (0 when not estimated).
        offset_var: its posterior variance, px^2 (0 when not estimated).
    """

    R: np.ndarray
    t: np.ndarray
    X: np.ndarray
    offset: float = 0.0
    offset_var: float = 0.0


def refine_pose_ba(cam: Camera, R: np.ndarray, t: np.ndarray, prev: np.ndarray, cur: np.ndarray,
                   weights: np.ndarray | None = None, iterations: int = 5, huber: float | None = None,
                   offset_var: float | None = None, sigma_px: float = 0.4) -> BAResult:
    """Two-view stereo bundle adjustment: motion and every point's 3D position together.

    Each point has four observations, ``prev = (u_l, v_l, u_r, v_r)`` in the previous frame and
    ``cur`` in the current one; its 3D position ``X`` (previous camera) is free. Minimises the
    (weighted) squared reprojection error of all eight coordinates; the points are eliminated by
    the Schur complement, so each step solves one small system for the motion.

    Optionally (``offset_var`` given) a constant column offset ``c`` of the right image is
    estimated too (``u_r = projection + c`` in both frames; a rectification error that biases every
    disparity by ``-c`` and so the scale): forward motion makes it observable, because the depth
    change of near and far points must agree with one translation. ``c`` has a zero-mean Gaussian
    prior of variance ``offset_var`` px^2; pass observations already corrected by the running
    estimate, so that ``c`` is its increment.

    Args:
        cam: stereo intrinsics.
        R, t: initial motion ``T_next_prev``.
        prev, cur: observations, shape (N, 4) each, pixels.
        weights: per-point weights (N,) (normalised to mean 1 inside), or None.
        iterations: Gauss-Newton steps.
        huber: when set, Huber down-weighting of points whose 8-residual norm exceeds it, pixels.
        offset_var: prior variance of the right-image column offset, px^2; None: not estimated.
        sigma_px: assumed pixel noise, for the offset's prior weight and posterior variance.

    Returns:
        A :class:`BAResult`.
    """
    with_offset = offset_var is not None
    k = 7 if with_offset else 6
    c = 0.0
    X = triangulate(cam, prev[:, :2], prev[:, 2])
    w0 = np.ones(len(prev)) if weights is None else np.asarray(weights, np.float64)
    w0 = w0 / max(float(w0.mean()), 1e-12)
    shift = np.array([0.0, 0.0, 1.0, 0.0])
    S = np.eye(k)
    for _ in range(iterations):
        system = _ba_normal_equations(cam, R, t, X, prev - c * shift, cur - c * shift, w0,
                                      huber, k)
        if with_offset:
            _add_offset_terms(system, c, offset_var, sigma_px)
        S, dG, dX = _ba_schur_solve(system)
        if dG is None:
            break
        R, t = _apply_update(R, t, dG[:6])
        X = X + dX
        if with_offset:
            c += float(dG[6])
        if np.linalg.norm(dG) < 1e-10:
            break
    var = 0.0
    if with_offset:
        try:
            var = float(np.linalg.inv(S)[6, 6]) * sigma_px ** 2
        except np.linalg.LinAlgError:
            var = float(offset_var)
    return BAResult(R=R, t=t, X=X, offset=c, offset_var=var)


@dataclass
class _BASystem:
    """The whitened normal equations of one bundle-adjustment step.

    Attributes:
        Htt, gT: global block (k, k) and gradient (k,) (motion [, right-image offset]).
        Htx: global-point blocks (n, k, 3); Hxx, gX: point blocks (n, 3, 3), gradients (n, 3).
        g0, r0w, JX0n: the previous frame's weights of its right columns (n,), weighted
            residuals (4n,) and point Jacobians (n, 4, 3), for the offset terms.
    """

    Htt: np.ndarray
    gT: np.ndarray
    Htx: np.ndarray
    Hxx: np.ndarray
    gX: np.ndarray
    g0: np.ndarray
    r0w: np.ndarray
    JX0n: np.ndarray


def _ba_normal_equations(cam: Camera, R: np.ndarray, t: np.ndarray, X: np.ndarray,
                         prev: np.ndarray, cur: np.ndarray, w0: np.ndarray,
                         huber: float | None, k: int) -> _BASystem:
    """Whitened normal equations of :func:`refine_pose_ba` at (R, t, X) for observations
    ``prev``/``cur`` (already corrected by the offset); ``k`` = 7 keeps a column for the offset."""
    n = len(prev)
    I3 = np.eye(3)
    r0, J0, _ = stereo_residuals(cam, I3, np.zeros(3), X, prev)
    r1, J1, _ = stereo_residuals(cam, R, t, X, cur)
    w = w0
    if huber is not None:
        e = np.sqrt(np.sum(r0 ** 2, 1) + np.sum(r1 ** 2, 1))
        w = w0 * np.minimum(1.0, huber / np.maximum(e, 1e-12))
    sw4 = np.repeat(np.sqrt(w), 4)[:, None]
    # whitened (weighted) rows, stacked as (4N, k): global parameters (motion [, offset])
    G1 = np.zeros((4 * n, k))
    G1[:, :6] = J1.reshape(-1, 6)
    if k == 7:
        G1[2::4, 6] = 1.0
    G1 *= sw4
    JX0 = J0[..., 3:].reshape(-1, 3) * sw4            # d r0 / d X (identity motion)
    JX1 = (J1[..., 3:].reshape(-1, 3) @ R) * sw4      # d r1 / d X
    r0w = r0.reshape(-1) * sw4[:, 0]
    r1w = r1.reshape(-1) * sw4[:, 0]
    Htt = G1.T @ G1
    gT = G1.T @ r1w
    G1n, JX0n, JX1n = G1.reshape(n, 4, k), JX0.reshape(n, 4, 3), JX1.reshape(n, 4, 3)
    Htx = np.matmul(G1n.transpose(0, 2, 1), JX1n)                       # (n, k, 3)
    Hxx = (np.matmul(JX0n.transpose(0, 2, 1), JX0n) + np.matmul(JX1n.transpose(0, 2, 1), JX1n)
           + 1e-9 * I3)
    gX = (np.matmul(JX0n.transpose(0, 2, 1), r0w.reshape(n, 4, 1))
          + np.matmul(JX1n.transpose(0, 2, 1), r1w.reshape(n, 4, 1)))[..., 0]   # (n, 3)
    return _BASystem(Htt, gT, Htx, Hxx, gX, g0=sw4[2::4, 0], r0w=r0w, JX0n=JX0n)


def _add_offset_terms(system: _BASystem, c: float, offset_var: float, sigma_px: float) -> None:
    """Add the previous frame's right columns (they depend on the offset too) and the offset's
    prior to the offset row of ``system``, in place."""
    g0 = system.g0
    system.Htt[6, 6] += float(np.sum(g0 ** 2)) + sigma_px ** 2 / offset_var
    system.gT[6] += float(np.sum(g0 * system.r0w[2::4])) + sigma_px ** 2 / offset_var * c
    system.Htx[:, 6, :] += g0[:, None] * system.JX0n[:, 2, :]


def _ba_schur_solve(system: _BASystem):
    """Eliminate the points (Schur complement) and solve for the global and point updates.

    Returns:
        ``(S, dG, dX)``: the reduced system (k, k), the global update (k,) and the point
        updates (n, 3); ``dG`` and ``dX`` are None when ``S`` is singular.
    """
    Htt, gT, Htx, gX = system.Htt, system.gT, system.Htx, system.gX
    k = Htt.shape[0]
    Hxx_inv = np.linalg.inv(system.Hxx)
    A = np.matmul(Htx, Hxx_inv)                                            # (n, k, 3)
    S = Htt - np.tensordot(A, Htx, axes=([0, 2], [0, 2])) + 1e-9 * np.eye(k)
    b = gT - np.tensordot(A, gX, axes=([0, 2], [0, 1]))
    try:
        dG = -np.linalg.solve(S, b)
    except np.linalg.LinAlgError:
        return S, None, None
    dX = -np.matmul(Hxx_inv, (gX + np.matmul(Htx.transpose(0, 2, 1), dG))[..., None])[..., 0]
    return S, dG, dX
