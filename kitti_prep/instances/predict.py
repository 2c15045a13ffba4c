"""Candidates from predicted motion: a triplet of masks that one constant velocity explains.

For an instance ``c`` of frame t and masks ``p`` of t-1 and ``n`` of t+1 (all in frame t's pixel
grid, after the camera rotation is compensated), the constant-velocity step is estimated from the
outer frames only, ``d = (ref(n) - ref(p)) / 2``, so that t's own mask plays no part in it. ``p``
moved by ``+d`` and ``n`` moved by ``-d`` are where the object should be at t; each must fit ``c``.
The fit is an IoU that does not count the pixels another detection covers (at t, or at the
source frame once moved by ``d``): a partly hidden object is compared on its visible part only,
and the part an occluder hides is neither evidence for nor against it. The reference points are
the mask centres and, per axis, the bounding-box edge away from a side cut by the image border or
by a nearer mask (see :mod:`kitti_prep.instances.occlusion`), and along an axis where an outer
mask is cut on both sides, no step at all (nothing of it measures the step there), provided the
outer frames agree: t-1's mask moved by ``2 d`` fits t+1's mask; the best counts.

A triplet fits when both fits reach ``AlignParams.fit_min``: the match is confirmed by consistent
motion on both sides of t, so a neighbour cannot be taken by a coincidence of one side.
"""

from __future__ import annotations

import numpy as np

from kitti_prep.instances.crops import Inst, shifted, window

__all__ = ["triplet_fits", "step_references"]


def _hidden(insts: list[Inst], of: Inst, y0: int, y1: int, x0: int, x1: int,
            d: tuple[int, int] = (0, 0)) -> np.ndarray:
    """Pixels of the window that the masks nearer than ``of`` cover, moved by ``d`` = (du, dv)."""
    out = np.zeros((y1 - y0, x1 - x0), bool)
    for k in of.nearer:
        out |= window(insts[k], y0 - d[1], y1 - d[1], x0 - d[0], x1 - d[0])
    return out


def masked_fit(src: list[Inst], s: int, d: tuple[int, int], cur: list[Inst], i: int,
               hw: tuple[int, int]) -> float:
    """IoU of ``src[s]`` moved by ``d`` = (du, dv) pixels into t with ``cur[i]``, not counting the
    pixels that the masks nearer than either (:attr:`Inst.nearer`) cover: at t, and in the source
    frame moved by ``d``.

    Args:
        src: masks of the source frame (t-1 or t+1) in t's grid; s: the one moved.
        d: integer shift (du, dv).
        cur: masks of t; i: the one compared.
        hw: image (height, width); the window is clipped to it.

    Returns:
        The fit in [0, 1] (0 when the masks do not overlap).
    """
    pred, c = shifted(src[s], d), cur[i]
    y0, y1 = max(min(pred.y0, c.y0), 0), min(max(pred.y1, c.y1), hw[0])
    x0, x1 = max(min(pred.x0, c.x0), 0), min(max(pred.x1, c.x1), hw[1])
    if y1 <= y0 or x1 <= x0:
        return 0.0
    pm, cm = window(pred, y0, y1, x0, x1), window(c, y0, y1, x0, x1)
    inter = np.count_nonzero(pm & cm)
    if inter == 0:
        return 0.0
    diff = pm ^ cm
    if c.nearer:
        diff &= ~_hidden(cur, c, y0, y1, x0, x1)
    if pred.nearer:
        diff &= ~_hidden(src, pred, y0, y1, x0, x1, d)
    return inter / float(inter + np.count_nonzero(diff))


def step_references(trio: tuple[Inst, Inst, Inst]) -> list[np.ndarray]:
    """Reference points (u, v) of t-1 and t+1 for the step estimate: the centres, and per axis the
    bounding-box edge away from a cut side (when one side is cut in any of the three frames).

    Where the mask of t-1 or t+1 is cut on both sides of an axis (a parked car seen between two
    passing ones, a car seen through a gap), neither its centre nor an edge moves with the object
    along that axis, so each of those points is also tried with the still step along that axis
    (the same value in both frames), and along each such axis alone when there are two.
    :func:`triplet_fits` takes such a step only where t-1's mask moved by twice it fits t+1's.

    Returns:
        One to eight arrays of shape (2, 2): rows t-1 and t+1, columns (u, v).
    """
    return [r for r, _ in _references(trio)]


def _references(trio: tuple[Inst, Inst, Inst]) -> list[tuple[np.ndarray, bool]]:
    """:func:`step_references`, each with whether it takes the still step along an axis."""
    p, c, n = trio
    centre = np.stack([p.centre, n.centre]).astype(np.float64)
    ref = centre.copy()
    still = []  # the axes along which an outer mask is cut on both sides
    for axis, (lo, hi) in enumerate(((0, 1), (2, 3))):
        if any(x.touch[lo] and x.touch[hi] for x in (p, n)):  # no point of it moves with it
            still.append(axis)
        lo_cut = any(x.touch[lo] for x in trio)
        hi_cut = any(x.touch[hi] for x in trio)
        if lo_cut == hi_cut:
            continue
        if hi_cut:  # the low edge moves with the object
            ref[:, axis] = [p.x0 if axis == 0 else p.y0, n.x0 if axis == 0 else n.y0]
        else:
            ref[:, axis] = [(p.x1 if axis == 0 else p.y1) - 1, (n.x1 if axis == 0 else n.y1) - 1]
    bases = [centre] if np.array_equal(ref, centre) else [centre, ref]
    out = [(b, False) for b in bases]
    for axes in ([still[0]], [still[1]], still) if len(still) == 2 else [still] * len(still):
        for base in bases:
            r = base.copy()
            r[:, axes] = 0.0
            out.append((r, True))
    return out


def triplet_fits(cur: list[Inst], prev: list[Inst], nxt: list[Inst], compatible: np.ndarray,
                 skip: np.ndarray, hw: tuple[int, int], max_step: float,
                 fit_min: float) -> dict[tuple[int, int, int], float]:
    """The triplets (t-1, t, t+1) that one constant velocity explains (see the module doc).

    Args:
        cur, prev, nxt: masks of t, t-1 and t+1, all in t's pixel grid.
        compatible: whether classes may match, shape (N, P + Q) bool (columns: prev, then nxt).
        skip: triplets not to test (already matched with a high IoU on both sides), shape
            (N, P, Q) bool.
        hw: image (height, width).
        max_step: largest step per frame, pixels.
        fit_min: smallest fit kept.

    Returns:
        ``{(i, j, l): fit}`` for every triplet whose two fits are at least ``fit_min``; the fit
        is the smaller of the two (the better reference point wins).
    """
    out: dict[tuple[int, int, int], float] = {}
    n_prev = len(prev)
    cp = np.array([p.centre for p in prev])  # (P, 2)
    cn = np.array([q.centre for q in nxt])  # (Q, 2)
    size_p = np.array([p.crop.shape for p in prev], np.float64)  # (P, 2) rows (h, w)
    size_n = np.array([q.crop.shape for q in nxt], np.float64)
    mid = (cp[:, None, :] + cn[None, :, :]) / 2  # (P, Q, 2)
    step = np.hypot(*np.moveaxis(cn[None, :, :] - cp[:, None, :], -1, 0)) / 2  # (P, Q)
    size = np.maximum(size_p[:, None, :], size_n[None, :, :])  # (P, Q, 2)
    box_p = np.array([[p.x0, p.x1, p.y0, p.y1] for p in prev], np.float64)  # (P, 4)
    box_n = np.array([[q.x0, q.x1, q.y0, q.y1] for q in nxt], np.float64)
    half = (cn[None, :, :] - cp[:, None, :]) / 2  # (P, Q, 2) centre step (du, dv)
    # boxes moved to t by the centre step: (P, Q, 4) for t-1 and for t+1
    moved_p = box_p[:, None, :] + np.repeat(half, 2, axis=-1)
    moved_n = box_n[None, :, :] - np.repeat(half, 2, axis=-1)
    for i, c in enumerate(cur):
        ok = (compatible[i, :n_prev, None] & compatible[i, None, n_prev:] & ~skip[i]
              & (step <= max_step))
        tol_w = 0.5 * np.maximum(size[..., 1], c.crop.shape[1])
        tol_h = 0.5 * np.maximum(size[..., 0], c.crop.shape[0])
        ok &= (np.abs(mid[..., 0] - c.centre[0]) <= tol_w) & (np.abs(mid[..., 1] - c.centre[1])
                                                               <= tol_h)
        for moved in (moved_p, moved_n):  # the moved boxes must overlap t's box (2 px slack)
            ok &= ((moved[..., 0] < c.x1 + 2) & (moved[..., 1] > c.x0 - 2)
                   & (moved[..., 2] < c.y1 + 2) & (moved[..., 3] > c.y0 - 2))
        for j, l in zip(*np.nonzero(ok)):
            j, l = int(j), int(l)
            best = 0.0
            for ref, still in _references((prev[j], c, nxt[l])):
                half = (ref[1] - ref[0]) / 2
                d = (int(round(float(half[0]))), int(round(float(half[1]))))
                if still and masked_fit(prev, j, (2 * d[0], 2 * d[1]), nxt, l, hw) < fit_min:
                    continue  # a still step must map t-1's mask onto t+1's (outer frames only)
                fit_p = masked_fit(prev, j, d, cur, i, hw)
                if fit_p < fit_min or fit_p <= best:
                    continue
                fit_n = masked_fit(nxt, l, (-d[0], -d[1]), cur, i, hw)
                best = max(best, min(fit_p, fit_n))
            if best >= fit_min:
                out[(i, j, l)] = best
    return out
