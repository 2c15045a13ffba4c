"""Baseline: struct2depth's instance alignment rule, re-implemented for comparison.

struct2depth (Casser et al. 2019, tensorflow/models research/struct2depth, ``alignment.align``)
works on one label map per frame. For every id of frame t-1 in ascending order (background 0
included, which in practice consumes the background of the other frames), it takes the id of
frame t with the largest IoU among those not yet taken (the first one on a tie); if that IoU
exceeds 0.3 it takes, from that id of frame t, the id of frame t+1 with the largest IoU among
those not yet taken; if that also exceeds 0.3, the three regions get frame t-1's id. The rule is
greedy, follows id order, ignores classes and is chained t-1 -> t -> t+1.

:func:`struct2depth_align_masks` gives the rule the same filtered detections as
:func:`kitti_prep.instances.align.align_triplet` (class, score, area) painted into label maps in
detection order (a later mask overwrites an earlier one, as painting a detector's output does),
so the two differ only in the matching.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from kitti_prep.errors import ShapeError
from kitti_prep.instances.align import AlignResult, filter_triplet
from kitti_prep.instances.params import AlignParams
from kitti_prep.sample import InstanceMask

__all__ = ["struct2depth_align", "struct2depth_align_masks"]


def _iou_table(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of every id pair of two label maps, shape (max(a)+1, max(b)+1); NaN for empty unions."""
    na, nb = int(a.max()) + 1, int(b.max()) + 1
    joint = np.bincount(a.ravel().astype(np.int64) * nb + b.ravel(), minlength=na * nb)
    joint = joint.reshape(na, nb).astype(np.float64)
    union = joint.sum(1)[:, None] + joint.sum(0)[None, :] - joint
    with np.errstate(invalid="ignore", divide="ignore"):
        return joint / union


def struct2depth_align(seg1: np.ndarray, seg2: np.ndarray, seg3: np.ndarray,
                       threshold_same: float = 0.3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """struct2depth's alignment of three label maps (t-1, t, t+1).

    Args:
        seg1, seg2, seg3: label maps, shape (H, W), non-negative integers, 0 background.
        threshold_same: IoU that a match must exceed (struct2depth: 0.3).

    Returns:
        Three label maps of the input dtype: the matched regions of each frame carry the id of
        their region in ``seg1``, everything else 0.

    Raises:
        ShapeError: the maps differ in shape or are not 2-D.
    """
    seg1, seg2, seg3 = (np.asarray(s) for s in (seg1, seg2, seg3))
    if seg1.ndim != 2 or not seg1.shape == seg2.shape == seg3.shape:
        raise ShapeError(f"label maps must be 2-D of one shape, got {seg1.shape}, {seg2.shape}, "
                         f"{seg3.shape}")
    iou12, iou23 = _iou_table(seg1, seg2), _iou_table(seg2, seg3)
    remaining2 = [int(v) for v in np.unique(seg2)]
    remaining3 = [int(v) for v in np.unique(seg3)]
    out = [np.zeros_like(s) for s in (seg1, seg2, seg3)]
    for sid in (int(v) for v in np.unique(seg1)):
        best2, id2 = -np.inf, -1
        for cand in remaining2:
            if iou12[sid, cand] > best2:  # NaN never wins, as in the original
                best2, id2 = iou12[sid, cand], cand
        if not best2 > threshold_same:
            continue
        best3, id3 = -np.inf, -1
        for cand in remaining3:
            if iou23[id2, cand] > best3:
                best3, id3 = iou23[id2, cand], cand
        if best3 > threshold_same:
            out[0][seg1 == sid] = sid
            out[1][seg2 == id2] = sid
            out[2][seg3 == id3] = sid
            remaining2.remove(id2)
            remaining3.remove(id3)
    return out[0], out[1], out[2]


def struct2depth_align_masks(masks_prev: Sequence[InstanceMask], masks_t: Sequence[InstanceMask],
                             masks_next: Sequence[InstanceMask], *, image_hw: tuple[int, int],
                             params: AlignParams | None = None,
                             threshold_same: float = 0.3) -> AlignResult:
    """The struct2depth rule on detections, with the result in :class:`AlignResult` form.

    Detections pass the same class/score/area filters as :func:`align_triplet`, are painted into
    one label map per frame (id = 1 + position among the kept detections, later over earlier) and
    aligned by :func:`struct2depth_align`. Output ids are renumbered 1..M in struct2depth's order.

    Args:
        masks_prev, masks_t, masks_next: detections per frame, masks (H, W) bool.
        image_hw: (height, width).
        params: filter thresholds (the matching thresholds are not used).
        threshold_same: struct2depth's IoU threshold.

    Returns:
        :class:`AlignResult`; ``ious`` are the IoUs of the label-map regions (t-1, t) and (t, t+1);
        ``dropped`` has the filter counts and ``unmatched`` for the kept masks of t left out.
    """
    params = params or AlignParams()
    hw = (int(image_hw[0]), int(image_hw[1]))
    kept, dropped = filter_triplet(masks_prev, masks_t, masks_next, hw, params)
    if max(len(k) for k in kept) > 255:
        raise ShapeError("more than 255 instances in one frame do not fit a uint8 label map")
    segs = []
    for insts in kept:
        seg = np.zeros(hw, np.uint8)
        for k, inst in enumerate(insts):
            seg[inst.y0:inst.y1, inst.x0:inst.x1][inst.crop] = k + 1
        segs.append(seg)
    res = struct2depth_align(*segs, threshold_same=threshold_same)
    iou12, iou23 = _iou_table(segs[0], segs[1]), _iou_table(segs[1], segs[2])
    ids = [int(v) for v in np.unique(res[0]) if v != 0]
    m = len(ids)
    labels = np.zeros((3, *hw), np.uint8)
    classes = np.zeros(m, np.int16)
    scores = np.zeros(m, np.float32)
    ious = np.zeros((m, 2), np.float32)
    sources = np.zeros((m, 3), np.int32)
    for k, sid in enumerate(ids):
        src = []
        for f in range(3):
            region = res[f] == sid
            labels[f][region] = k + 1
            src.append(int(np.bincount(segs[f][region]).argmax()))  # the painted id there
        trio = [kept[f][src[f] - 1] for f in range(3)]
        classes[k] = trio[1].cls
        scores[k] = min(x.score for x in trio)
        ious[k] = (iou12[src[0], src[1]], iou23[src[1], src[2]])
        sources[k] = [x.index for x in trio]
    dropped["unmatched"] = len(kept[1]) - m
    return AlignResult(labels, classes, scores, ious, sources, dropped)
