"""Temporal alignment of instance masks over a (t-1, t, t+1) triplet, at native resolution.

The rule (docs/conventions.md, Instances), in order:

1. per frame, keep the rigid classes with ``score >= score_min`` and an area of at least
   ``min_area_px`` rescaled by image area (drops counted as ``class``, ``score``, ``area``);
2. optionally warp the masks of t-1 and t+1 into frame t by the camera's rotation-only
   homography ``K R K^-1`` (so that a turning camera keeps the overlap and a prediction by
   constant image velocity holds for the object's own motion);
3. per frame, decide which of two touching masks is nearer (``occlusion_order``, see
   :mod:`kitti_prep.instances.occlusion`) and mark the sides the nearer one covers;
4. with ``predicted_candidates``, find the triplets that one constant velocity explains (see
   :mod:`kitti_prep.instances.predict`): t-1's and t+1's masks, moved half their displacement
   towards t, both fit t's mask (an IoU that ignores the pixels nearer masks cover) by at least
   ``fit_min``, whatever their plain IoU (fast and partly hidden objects);
5. match frame t's instances to t-1 and, separately, to t+1, each as ONE optimal assignment
   (``scipy.optimize.linear_sum_assignment``) over compatible pairs (same class, or
   car/bus/truck when ``class_confusion``) with IoU >= ``iou_low`` or a fitting triplet; the
   weight is the larger of IoU and fit, refined with a constant-velocity guess
   (``motion_prediction``: t's mask moved by its centre motion on the other side of t, and the
   fit of the triplet the other side's partner makes) so that crossing objects do not swap;
6. accept an instance of t when both its matches have IoU >= ``iou_high``. When one is lower:
   with ``predicted_candidates``, accept it when the other is >= ``iou_high``, the weak one is
   >= ``iou_low``, the motions t-1 -> t and t -> t+1 agree in direction (``max_angle_deg``)
   and magnitude (``max_speed_ratio``) and, where the weak IoU is under 0.25 away from the image
   border, the weak side's mask moved by the solid side's motion fits t's mask (a neighbour
   overlapping by chance must not be taken); or when its triplet fits on both sides and
   the motion of the centre or of a box edge agrees, unless a side's partner overlaps t's mask
   less than ``iou_low`` while a mask of that side left without a partner overlaps it by at
   least ``iou_low``, and more, and moves like it (the object's own mask, cut so that its step
   was misjudged, is left and a neighbour was taken on the fit). Without
   ``predicted_candidates`` a low IoU (>= ``iou_low``) is accepted on the motion check alone.
   Else it is dropped as ``motion``.
   The points the motion check compares are set by ``motion_reference``: the mask centres
   (``"centre"``); along an axis where the masks touch one image border, the bounding-box edge
   inside the image (``"border"``); the same where a nearer mask of the same frame covers one
   side (``"occlusion"``, the default); or any of centre and bounding-box edges per axis
   (``"edges"``). An instance of t without a partner in t-1 or t+1 is dropped as ``unmatched``.

Output ids are 1..M, ordered by mask area at t (largest first); where masks of one frame overlap
the smaller id (the larger object, usually the nearer one) owns the pixel.

One module on purpose: every private function here is a step of :func:`align_triplet` (filter,
rotation-compensated warp into t, IoU assignment, direction check, painting) over the same
private ``_Inst`` records; apart, the steps would share that record type and nothing else uses
them. The thresholds are :mod:`kitti_prep.instances.params`, the candidates from predicted motion
:mod:`kitti_prep.instances.predict`, the occlusion rule :mod:`kitti_prep.instances.occlusion`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from kitti_prep.errors import MaskError, ShapeError
from kitti_prep.instances.crops import Inst as _Inst
from kitti_prep.instances.crops import iou as _iou
from kitti_prep.instances.crops import make_inst as _make_inst
from kitti_prep.instances.crops import shifted as _shifted
from kitti_prep.instances.occlusion import mark_occluded_sides
from kitti_prep.instances.params import AlignParams
from kitti_prep.instances.predict import masked_fit, triplet_fits
from kitti_prep.sample import RIGID_CLASSES, InstanceMask

__all__ = ["AlignParams", "AlignResult", "align_triplet", "DROP_RULES"]

DROP_RULES = ("class", "score", "area", "unmatched", "motion", "overflow")
"""Keys of :attr:`AlignResult.dropped`: detections dropped by the per-frame filters (counted over
the three frames), and instances of frame t dropped by matching."""

_MAX_IDS = 255  # uint8 label maps
_WEAK_IOU = 0.25  # below this, a weak side needs its own shape evidence (a fit) to be accepted


@dataclass
class AlignResult:
    """Aligned instances of one triplet.

    Attributes:
        labels: shape (3, H, W), uint8; id k in 1..M is the same object in t-1, t, t+1; 0 is
            background.
        classes: COCO class per id 1..M (majority over the three frames, frame t on a tie),
            shape (M,), int16.
        scores: minimum detector score over the three frames per id, shape (M,), float32.
        ious: IoU of each id's mask at t with its match in t-1 and in t+1 (after rotation
            compensation when applied), shape (M, 2), float32.
        sources: index of each id's mask in the input lists ``masks_prev``, ``masks_t``,
            ``masks_next``, shape (M, 3), int32.
        dropped: count per rule (see :data:`DROP_RULES`).
    """

    labels: np.ndarray
    classes: np.ndarray
    scores: np.ndarray
    ious: np.ndarray
    sources: np.ndarray
    dropped: dict[str, int] = field(default_factory=dict)


def _filter(masks: Sequence[InstanceMask], hw: tuple[int, int], params: AlignParams,
            min_area: float, dropped: dict[str, int], name: str) -> list[_Inst]:
    keep = []
    classes = set(params.classes)
    for i, m in enumerate(masks):
        mask = np.asarray(m.mask)
        if mask.shape != hw:
            raise MaskError(f"mask #{i} of frame {name} has shape {mask.shape}, the image is "
                            f"{hw[0]}x{hw[1]}")
        if int(m.category_id) not in classes:
            dropped["class"] += 1
            continue
        if not float(m.score) >= params.score_min:
            dropped["score"] += 1
            continue
        inst = _make_inst(i, int(m.category_id), float(m.score), mask.astype(bool, copy=False))
        if inst is None or inst.area < min_area:
            dropped["area"] += 1
            continue
        inst.touch = (inst.x0 == 0, inst.x1 == hw[1], inst.y0 == 0, inst.y1 == hw[0])
        keep.append(inst)
    return keep


def _rotation_homography(T_src_tgt: np.ndarray, K: np.ndarray) -> np.ndarray | None:
    """``H`` with ``x_src ~ H x_t`` for a pure rotation (None when the rotation is negligible)."""
    R = T_src_tgt[:3, :3]
    if np.allclose(R, np.eye(3), atol=1e-6):
        return None
    return K @ R @ np.linalg.inv(K)


def _warp_into_t(inst: _Inst, H_src_t: np.ndarray, hw: tuple[int, int]) -> _Inst | None:
    """Resample a mask of frame src on the pixel grid of frame t (nearest neighbour).

    Where the homography moves the four bounding-box corners by the same displacement within
    half a pixel it is, over this mask, a translation, and the mask is shifted instead.
    """
    H_t_src = np.linalg.inv(H_src_t)
    corners = np.array([[inst.x0 - 0.5, inst.y0 - 0.5, 1], [inst.x1 - 0.5, inst.y0 - 0.5, 1],
                        [inst.x0 - 0.5, inst.y1 - 0.5, 1], [inst.x1 - 0.5, inst.y1 - 0.5, 1]]).T
    p = H_t_src @ corners
    if np.any(p[2] <= 0):
        return None
    p = p[:2] / p[2]
    shift = p - corners[:2]
    if np.all(np.ptp(shift, axis=1) < 0.5):
        return _shifted(inst, shift.mean(axis=1))
    x0 = max(int(np.floor(p[0].min())), 0)
    x1 = min(int(np.ceil(p[0].max())) + 1, hw[1])
    y0 = max(int(np.floor(p[1].min())), 0)
    y1 = min(int(np.ceil(p[1].max())) + 1, hw[0])
    if x1 <= x0 or y1 <= y0:
        return None
    us = np.arange(x0, x1, dtype=np.float64)[None, :]
    vs = np.arange(y0, y1, dtype=np.float64)[:, None]
    H = H_src_t
    den = H[2, 0] * us + (H[2, 1] * vs + H[2, 2])
    su = np.rint((H[0, 0] * us + (H[0, 1] * vs + H[0, 2])) / den).astype(np.int32) - inst.x0
    sv = np.rint((H[1, 0] * us + (H[1, 1] * vs + H[1, 2])) / den).astype(np.int32) - inst.y0
    ok = (su >= 0) & (su < inst.crop.shape[1]) & (sv >= 0) & (sv < inst.crop.shape[0])
    out = np.zeros(ok.shape, bool)
    out[ok] = inst.crop[sv[ok], su[ok]]
    warped = _make_inst(inst.index, inst.cls, inst.score, out, y0, x0)
    if warped is not None:
        warped.touch, warped.nearer = inst.touch, inst.nearer
    return warped


def _compatible(a: int, b: int, params: AlignParams) -> bool:
    """Same class, or two vehicle classes (car, bus, truck) when confusion is allowed."""
    return a == b or (params.class_confusion and a in RIGID_CLASSES and b in RIGID_CLASSES)


def _iou_matrix(cur: list[_Inst], other: list[_Inst], params: AlignParams) -> np.ndarray:
    """IoU of compatible pairs, shape (N, P), float64; -1 where the classes are incompatible."""
    iou = np.full((len(cur), len(other)), -1.0)
    for i, a in enumerate(cur):
        for j, b in enumerate(other):
            if _compatible(a.cls, b.cls, params):
                iou[i, j] = _iou(a, b)
    return iou


def _assign(cur: list[_Inst], other: list[_Inst], iou: np.ndarray, params: AlignParams,
            predicted: list[_Inst | None] | None = None,
            fit: np.ndarray | None = None) -> np.ndarray:
    """Optimal one-to-one assignment of ``cur`` to ``other`` (``linear_sum_assignment``).

    A pair is a candidate when its classes are compatible and its IoU is >= ``iou_low``, or when
    it belongs to a triplet that one constant velocity explains (``fit`` >= ``fit_min``, see
    :mod:`kitti_prep.instances.predict`). Its weight is the largest of its IoU, its fit and the
    IoU of the constant-velocity prediction ``predicted[i]`` (``cur[i]`` moved by its motion on
    the other side of t), less ``confusion_penalty`` for different classes. The assignment
    maximises the summed weight.

    Args:
        fit: triplet fit per pair, shape (N, P), 0 where none.

    Returns:
        partner index into ``other`` per instance of ``cur`` (-1: none), shape (N,), int64.
    """
    n, p = iou.shape
    partner = np.full(n, -1, np.int64)
    if n == 0 or p == 0:
        return partner
    weight = np.zeros((n, p))
    for i in range(n):
        for j in range(p):
            f = 0.0 if fit is None else float(fit[i, j])
            if iou[i, j] < params.iou_low and f < params.fit_min:
                continue
            w = max(iou[i, j], f)
            if predicted is not None and predicted[i] is not None:
                w = max(w, _iou(predicted[i], other[j]))
            if cur[i].cls != other[j].cls:
                w -= params.confusion_penalty
            weight[i, j] = max(w, 1e-9)  # still a valid edge
    rows, cols = linear_sum_assignment(weight, maximize=True)
    for i, j in zip(rows, cols):
        if weight[i, j] > 0:
            partner[i] = j
    return partner


def _side_fits(fits: dict[tuple[int, int, int], float], shape: tuple[int, int, int],
               p_idx: np.ndarray | None = None, n_idx: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
    """Per-side fit matrices (N, P) and (N, Q) from the triplet fits: the best over the other
    side's masks, or, given the other side's partners, the fit of the triplet they make."""
    fit_p, fit_n = np.zeros(shape[:2]), np.zeros((shape[0], shape[2]))
    for (i, j, l), f in fits.items():
        if n_idx is None or n_idx[i] == l:
            fit_p[i, j] = max(fit_p[i, j], f)
        if p_idx is None or p_idx[i] == j:
            fit_n[i, l] = max(fit_n[i, l], f)
    return fit_p, fit_n


def _predictions(cur: list[_Inst], other: list[_Inst], partner: np.ndarray,
                 sign: float) -> list[_Inst | None]:
    """``cur[i]`` moved by ``sign * (cur[i].centre - other[partner[i]].centre)`` (None: no partner)."""
    return [None if partner[i] < 0 else _shifted(c, sign * (c.centre - other[partner[i]].centre))
            for i, c in enumerate(cur)]


def _reference_points(trio: tuple[_Inst, _Inst, _Inst], mode: str) -> list[list[np.ndarray]]:
    """Candidate points that move with the object in t-1, t, t+1 (one list of 3 per candidate).

    ``"centre"``: the mask centres. ``"border"``: per axis, when the masks touch one image border
    (in any of the three frames) the visible centre slides as the object enters or leaves the
    view, so the bounding-box edge inside the image is used in all three frames. ``"edges"``: per
    axis any of the centre, the low and the high bounding-box edge (the same choice in the three
    frames): an occluder or the border hides one side of an object, the other side's edge still
    moves with it.
    """
    centre = [x.centre.astype(np.float64) for x in trio]
    if mode == "occlusion":
        mode = "border"  # the sides covered by nearer masks are marked in ``touch`` too
    if mode == "centre":
        return [centre]
    per_axis = []
    for axis, (lo, hi) in enumerate(((0, 1), (2, 3))):
        c = [p[axis] for p in centre]
        lo_edge = [float(x.x0 if axis == 0 else x.y0) for x in trio]
        hi_edge = [float((x.x1 if axis == 0 else x.y1) - 1) for x in trio]
        if mode == "edges":
            per_axis.append([c, lo_edge, hi_edge])
            continue
        lo_cut = any(x.touch[lo] for x in trio)
        hi_cut = any(x.touch[hi] for x in trio)
        if lo_cut == hi_cut:  # neither (the centre is fine) or both (nothing better)
            per_axis.append([c])
        else:
            per_axis.append([lo_edge if hi_cut else hi_edge])
    return [[np.array([u[f], v[f]]) for f in range(3)] for u in per_axis[0] for v in per_axis[1]]


def _at_border(trio: tuple[_Inst, _Inst, _Inst], hw: tuple[int, int]) -> bool:
    """Whether any of the three masks touches the image border (its shape is cut there)."""
    return any(x.x0 <= 0 or x.y0 <= 0 or x.x1 >= hw[1] or x.y1 >= hw[0] for x in trio)


def _weak_side_fits(prev: list[_Inst], cur: list[_Inst], nxt: list[_Inst],
                    ijl: tuple[int, int, int], weak_prev: bool, hw: tuple[int, int],
                    params: AlignParams) -> bool:
    """Whether the weak side's mask, moved to t by the motion of the solid side (constant
    velocity), fits t's mask (:func:`kitti_prep.instances.predict.masked_fit` >= ``fit_min``)."""
    j, i, l = ijl
    c = cur[i].centre
    if weak_prev:  # t-1 = t - (t+1 - t): the t-1 mask moves to t by the t -> t+1 step
        d = np.rint(nxt[l].centre - c).astype(int)
        return masked_fit(prev, j, (int(d[0]), int(d[1])), cur, i, hw) >= params.fit_min
    d = np.rint(c - prev[j].centre).astype(int)
    return masked_fit(nxt, l, (-int(d[0]), -int(d[1])), cur, i, hw) >= params.fit_min


def _own_mask_left(trio: tuple[_Inst, _Inst, _Inst], side: int, side_insts: list[_Inst],
                   iou_row: np.ndarray, partner: int, used: set[int], params: AlignParams) -> bool:
    """Whether the object's own mask of one side is left over while a neighbour's was taken.

    True when the side's partner overlaps t's mask less than ``iou_low`` (it was taken on the
    fit alone: a neighbour moved by a step that a misjudged, cut mask makes plausible) and a mask
    of that side that no instance of t took overlaps t's mask by at least ``iou_low``, and more,
    with a motion through t's mask and the other side's partner that agrees
    (:func:`motion_agrees` on the ``motion_reference`` points). A spurious mask or a slow
    neighbour lying on a fast car's mask does not move like it, and does not count.

    Args:
        trio: the assigned masks of t-1, t, t+1; side: 0 (t-1) or 2 (t+1), the side tested.
        side_insts: the masks of that side; iou_row: their IoU with t's mask, shape (P,), -1
            where incompatible; partner: the assigned one; used: those assigned to any
            instance of t.
    """
    own = iou_row[partner]
    if own >= params.iou_low:
        return False
    for j, v in enumerate(iou_row):
        if j in used or v < params.iou_low or v <= own:
            continue
        alt = list(trio)
        alt[side] = side_insts[j]
        if any(motion_agrees(*pts, params)
               for pts in _reference_points(tuple(alt), params.motion_reference)):
            return True
    return False


def motion_agrees(c_prev: np.ndarray, c_t: np.ndarray, c_next: np.ndarray,
                  params: AlignParams) -> bool:
    """Whether the centre motions t-1 -> t and t -> t+1 agree in direction and magnitude.

    Args:
        c_prev, c_t, c_next: mask centres (u, v) in pixels, in frame t's pixel grid.
        params: ``max_angle_deg``, ``max_speed_ratio``, ``min_motion_px``.

    Returns:
        True when both motions are shorter than ``min_motion_px`` (no reliable direction), or
        their angle is at most ``max_angle_deg`` (tested only when both are at least
        ``min_motion_px`` long) and the ratio of their lengths (each at least ``min_motion_px``)
        is at most ``max_speed_ratio``.
    """
    d1, d2 = np.asarray(c_t) - np.asarray(c_prev), np.asarray(c_next) - np.asarray(c_t)
    m1, m2 = float(np.hypot(*d1)), float(np.hypot(*d2))
    floor = params.min_motion_px
    if max(m1, m2) / max(min(m1, m2), floor) > params.max_speed_ratio:
        return False
    if min(m1, m2) >= floor:
        cos = float(np.dot(d1, d2)) / (m1 * m2)
        if np.arccos(np.clip(cos, -1.0, 1.0)) > np.deg2rad(params.max_angle_deg):
            return False
    return True


def align_triplet(masks_prev: Sequence[InstanceMask], masks_t: Sequence[InstanceMask],
                  masks_next: Sequence[InstanceMask], *, image_hw: tuple[int, int],
                  params: AlignParams | None = None, T_src_tgt: np.ndarray | None = None,
                  K: np.ndarray | None = None) -> AlignResult:
    """Align the instances of t-1, t, t+1 so that one id is one object in all three frames.

    Args:
        masks_prev, masks_t, masks_next: detections of each frame, masks (H, W) bool at native
            size ``image_hw``.
        image_hw: (height, width) of the three images.
        params: thresholds (defaults: :class:`AlignParams`).
        T_src_tgt: optional ego-motion, shape (2, 4, 4): ``[0]`` maps points of camera t to
            camera t-1, ``[1]`` to camera t+1. Its rotation is compensated before matching when
            ``params.compensate_rotation`` and ``K`` are given.
        K: intrinsics of the native-size left image, shape (3, 3), pixels.

    Returns:
        :class:`AlignResult` with label maps (3, H, W) uint8 and per-id class, score, IoUs, sources
        and the drop counts per rule.

    Raises:
        ShapeError: bad ``image_hw``, ``T_src_tgt`` or ``K`` shape.
        MaskError: a mask whose shape is not ``image_hw``.
    """
    params = params or AlignParams()
    hw, homographies = _check_geometry(image_hw, params, T_src_tgt, K)
    (prev, cur, nxt), dropped = filter_triplet(masks_prev, masks_t, masks_next, hw, params)
    if params.motion_reference == "occlusion" or params.predicted_candidates:
        for insts in (prev, cur, nxt):
            mark_occluded_sides(insts, params.occlusion_order,
                                sides=params.motion_reference == "occlusion")
    prev_t, next_t = _in_t(prev, homographies[0], hw), _in_t(nxt, homographies[1], hw)
    m = _match(cur, prev_t, next_t, hw, params)
    accepted = _accepted(m, cur, prev_t, next_t, hw, params, dropped)
    accepted.sort(key=lambda x: (-cur[x[0]].area, cur[x[0]].index))
    if len(accepted) > _MAX_IDS:
        dropped["overflow"] += len(accepted) - _MAX_IDS
        accepted = accepted[:_MAX_IDS]
    return _paint(accepted, (prev, cur, nxt), m, hw, dropped)


def _check_geometry(image_hw, params: AlignParams, T_src_tgt, K):
    """``(hw, homographies)``: the image size and, per outer frame, the rotation homography
    ``x_src ~ H x_t`` (3, 3) to compensate, or None.

    Raises:
        ShapeError: bad ``image_hw``, ``T_src_tgt`` or ``K`` shape.
    """
    if len(image_hw) != 2 or min(image_hw) <= 0:
        raise ShapeError(f"image_hw must be a positive (height, width), got {image_hw!r}")
    hw = (int(image_hw[0]), int(image_hw[1]))
    homographies: list[np.ndarray | None] = [None, None]
    if T_src_tgt is not None and K is not None and params.compensate_rotation:
        T = np.asarray(T_src_tgt, np.float64)
        Km = np.asarray(K, np.float64)
        if T.shape != (2, 4, 4):
            raise ShapeError(f"T_src_tgt must have shape (2, 4, 4), got {T.shape}")
        if Km.shape != (3, 3):
            raise ShapeError(f"K must have shape (3, 3), got {Km.shape}")
        if np.all(np.isfinite(T)):
            homographies = [_rotation_homography(T[0], Km), _rotation_homography(T[1], Km)]
    return hw, homographies


def filter_triplet(masks_prev: Sequence[InstanceMask], masks_t: Sequence[InstanceMask],
                   masks_next: Sequence[InstanceMask], hw: tuple[int, int],
                   params: AlignParams) -> tuple[list[list[_Inst]], dict[str, int]]:
    """The detections of t-1, t and t+1 that pass the class, score and area rules.

    Args:
        masks_prev, masks_t, masks_next: detections, masks (H, W) bool of size ``hw``.
        hw: (height, width).
        params: the rules' thresholds.

    Returns:
        ``(kept, dropped)``: the kept instances of each frame (three lists) and the drop counts
        per rule of :data:`DROP_RULES` (all rules present, the filter rules counted).

    Raises:
        MaskError: a mask whose shape is not ``hw``.
    """
    dropped = {rule: 0 for rule in DROP_RULES}
    min_area = params.min_area_for(hw)
    kept = [_filter(m, hw, params, min_area, dropped, name)
            for m, name in ((masks_prev, "t-1"), (masks_t, "t"), (masks_next, "t+1"))]
    return kept, dropped


def _in_t(insts: list[_Inst], H: np.ndarray | None, hw: tuple[int, int]) -> list[_Inst]:
    """The instances of an outer frame warped into frame t by the rotation ``H`` (or as they
    are); one rotated out of view keeps its unwarped crop (it cannot match well)."""
    if H is None:
        return insts
    out = []
    for inst in insts:
        w = _warp_into_t(inst, H, hw)
        out.append(w if w is not None else inst)
    return out


@dataclass
class _Matches:
    """Partners of t's instances: ``p_idx``/``n_idx`` (N,) index into t-1 / t+1 (-1: none),
    ``iou_p``/``iou_n`` the IoU matrices (N, P) / (N, Q), ``p_iou``/``n_iou`` (N,) the IoU with
    the partner (0 without), ``fits`` the predicted-mask fit of tried (i, j, k) triplets."""

    p_idx: np.ndarray
    n_idx: np.ndarray
    iou_p: np.ndarray
    iou_n: np.ndarray
    p_iou: np.ndarray
    n_iou: np.ndarray
    fits: dict[tuple[int, int, int], float]


def _match(cur: list[_Inst], prev_t: list[_Inst], next_t: list[_Inst], hw: tuple[int, int],
           params: AlignParams) -> _Matches:
    """Assign each instance of t a partner at t-1 and at t+1 (IoU, predicted-mask fits and the
    constant-velocity refinement)."""
    iou_p, iou_n = _iou_matrix(cur, prev_t, params), _iou_matrix(cur, next_t, params)
    fits: dict[tuple[int, int, int], float] = {}
    if params.predicted_candidates and cur and prev_t and next_t:
        compatible = np.concatenate([iou_p, iou_n], axis=1) >= 0
        # a triplet with a high IoU on both sides is accepted on IoU alone
        skip = (iou_p[:, :, None] >= params.iou_high) & (iou_n[:, None, :] >= params.iou_high)
        fits = triplet_fits(cur, prev_t, next_t, compatible, skip, hw,
                            params.max_step_frac * hw[1], params.fit_min)
    shape = (len(cur), len(prev_t), len(next_t))
    fit_p, fit_n = _side_fits(fits, shape)
    p_idx = _assign(cur, prev_t, iou_p, params, fit=fit_p)
    n_idx = _assign(cur, next_t, iou_n, params, fit=fit_n)
    if params.motion_prediction:
        for _ in range(2):  # refine each side with the constant-velocity guess from the other
            fit_p, fit_n = _side_fits(fits, shape, p_idx, n_idx)
            new_n = _assign(cur, next_t, iou_n, params, _predictions(cur, prev_t, p_idx, +1.0),
                            fit_n)
            new_p = _assign(cur, prev_t, iou_p, params, _predictions(cur, next_t, n_idx, +1.0),
                            fit_p)
            if np.array_equal(new_n, n_idx) and np.array_equal(new_p, p_idx):
                break
            p_idx, n_idx = new_p, new_n
    rows = np.arange(len(cur))
    p_iou = np.where(p_idx >= 0, iou_p[rows, p_idx] if len(prev_t) else 0.0, 0.0)
    n_iou = np.where(n_idx >= 0, iou_n[rows, n_idx] if len(next_t) else 0.0, 0.0)
    return _Matches(p_idx, n_idx, iou_p, iou_n, p_iou, n_iou, fits)


def _accepted(m: _Matches, cur: list[_Inst], prev_t: list[_Inst], next_t: list[_Inst],
              hw: tuple[int, int], params: AlignParams,
              dropped: dict[str, int]) -> list[tuple[int, int, int]]:
    """The ``(i, j_prev, j_next)`` triplets that pass the motion rules; counts the others in
    ``dropped`` (``unmatched``, ``motion``)."""
    used_p = {int(j) for j in m.p_idx if j >= 0}
    used_n = {int(j) for j in m.n_idx if j >= 0}
    accepted = []
    for i, inst in enumerate(cur):
        if m.p_idx[i] < 0 or m.n_idx[i] < 0:
            dropped["unmatched"] += 1
            continue
        jp, jn = int(m.p_idx[i]), int(m.n_idx[i])
        trio = (prev_t[jp], inst, next_t[jn])
        lo, hi = sorted((m.p_iou[i], m.n_iou[i]))
        if lo < params.iou_high:
            # one solid side and a consistent motion, as before; where neither side is solid,
            # the predicted masks must fit on both sides and the motion agree
            ok = (lo >= params.iou_low
                  and (hi >= params.iou_high or not params.predicted_candidates)
                  and any(motion_agrees(*pts, params)
                          for pts in _reference_points(trio, params.motion_reference)))
            if ok and params.predicted_candidates and lo < _WEAK_IOU and not _at_border(trio, hw):
                # the weak side's mask, moved by the solid side's motion, must fit t's mask
                ok = _weak_side_fits(prev_t, cur, next_t, (jp, i, jn), m.p_iou[i] < m.n_iou[i],
                                     hw, params)
            if not ok and params.predicted_candidates:
                ok = (m.fits.get((i, jp, jn), 0.0) >= params.fit_min
                      and any(motion_agrees(*pts, params)
                              for pts in _reference_points(trio, "edges"))
                      and not _own_mask_left(trio, 0, prev_t, m.iou_p[i], jp, used_p, params)
                      and not _own_mask_left(trio, 2, next_t, m.iou_n[i], jn, used_n, params))
            if not ok:
                dropped["motion"] += 1
                continue
        accepted.append((i, jp, jn))
    return accepted


def _paint(accepted: list[tuple[int, int, int]], frames: tuple[list[_Inst], ...], m: _Matches,
           hw: tuple[int, int], dropped: dict[str, int]) -> AlignResult:
    """The result: accepted triplet ``k`` becomes id ``k + 1`` in the three label maps (id 1
    painted last, so it owns overlaps), with its class (majority, t's on a tie), lowest score,
    IoUs and source indices."""
    prev, cur, nxt = frames
    n = len(accepted)
    labels = np.zeros((3, *hw), np.uint8)
    classes = np.zeros(n, np.int16)
    scores = np.zeros(n, np.float32)
    ious = np.zeros((n, 2), np.float32)
    sources = np.zeros((n, 3), np.int32)
    for k in range(n - 1, -1, -1):
        i, jp, jn = accepted[k]
        trio = (prev[jp], cur[i], nxt[jn])
        for f, inst in enumerate(trio):
            labels[f, inst.y0:inst.y1, inst.x0:inst.x1][inst.crop] = k + 1
        cls = [x.cls for x in trio]
        classes[k] = max(set(cls), key=lambda c: (cls.count(c), c == trio[1].cls))
        scores[k] = min(x.score for x in trio)
        ious[k] = (m.p_iou[i], m.n_iou[i])
        sources[k] = (trio[0].index, trio[1].index, trio[2].index)
    return AlignResult(labels, classes, scores, ious, sources, dropped)
