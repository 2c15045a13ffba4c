"""The struct2depth baseline: its rule on label maps, and where it loses to the optimal assignment."""

from __future__ import annotations

import numpy as np
import pytest
from .instance_masks import HW, car

from kitti_prep.errors import ShapeError
from kitti_prep.instances.align import AlignParams, align_triplet
from kitti_prep.instances.struct2depth import struct2depth_align, struct2depth_align_masks


def _seg(*boxes, hw=(20, 30)):
    seg = np.zeros(hw, np.uint8)
    for sid, (v0, u0, h, w) in boxes:
        seg[v0:v0 + h, u0:u0 + w] = sid
    return seg


def test_struct2depth_align_keeps_the_id_of_frame_t_minus_1():
    s1 = _seg((5, (2, 2, 6, 8)), (9, (10, 15, 6, 8)))
    s2 = _seg((1, (2, 3, 6, 8)), (2, (10, 16, 6, 8)))
    s3 = _seg((7, (10, 17, 6, 8)), (4, (2, 4, 6, 8)))
    r1, r2, r3 = struct2depth_align(s1, s2, s3)
    assert np.array_equal(r1, s1)
    assert np.array_equal(r2 == 5, s2 == 1) and np.array_equal(r2 == 9, s2 == 2)
    assert np.array_equal(r3 == 5, s3 == 4) and np.array_equal(r3 == 9, s3 == 7)


def test_struct2depth_align_threshold_is_strict_and_chained():
    # IoU exactly 0.3 (13-wide boxes 7 columns apart: 6 shared of 20) is not enough
    s1 = _seg((1, (0, 0, 4, 13)))
    s2 = _seg((1, (0, 7, 4, 13)))  # overlap 6 columns, union 20: IoU 0.3
    assert not struct2depth_align(s1, s2, s2)[0].any()
    # the t -> t+1 step starts from t's match, not from t-1's mask
    s2 = _seg((1, (0, 1, 4, 13)))
    s3 = _seg((1, (0, 8, 4, 13)))  # IoU(s2, s3) 0.3, IoU(s1, s3) 5/21
    assert not struct2depth_align(s1, s2, s3)[0].any()
    assert struct2depth_align(s1, s2, _seg((1, (0, 7, 4, 13))))[0].any()  # IoU(s2, s3) 7/19


def test_struct2depth_align_rejects_maps_of_different_shapes():
    with pytest.raises(ShapeError, match="label maps must be 2-D of one shape"):
        struct2depth_align(np.zeros((4, 4), np.uint8), np.zeros((4, 5), np.uint8),
                           np.zeros((4, 4), np.uint8))


def greedy_trap():
    """Two cars driving left; P0 (id 1 at t-1) overlaps C1 (0.38) more than its own C0 (0.29).

    Widths 100 px; columns +400: P0 [55, 155), P1 [160, 260); C0 [0, 100), C1 [100, 200);
    N0 [-30, 70), N1 [68, 168). Greedy in id order gives C1 to P0 (and then N1), and P1 is left
    with C0 (IoU 0). The optimal assignment (0.29 + 0.25 > 0.38) keeps both cars, whose centre
    motions (-55 then -30 px, -60 then -32 px) agree.
    """
    def c(u):
        return car(100, 400 + u, w=100)

    return [[c(55), c(160)], [c(0), c(100)], [c(-30), c(68)]]


def test_struct2depth_greedy_fails_where_the_optimal_assignment_succeeds():
    frames = greedy_trap()
    base = struct2depth_align_masks(*frames, image_hw=HW)
    assert base.sources.tolist() == [[0, 1, 1]]  # one triplet only, and a wrong one (P0 ~ C1)
    ours = align_triplet(*frames, image_hw=HW)
    assert sorted(ours.sources.tolist()) == [[0, 0, 0], [1, 1, 1]]


def test_struct2depth_ignores_classes_and_motion():
    # a car that turns into a person-class detection at t+1 is still aligned by struct2depth when
    # the person class is kept, while a reversal at low IoU is accepted as well
    frames = [[car(150, 300)], [car(150, 370)], [car(150, 300)]]  # IoU 50/190 = 0.26 < 0.3
    assert len(struct2depth_align_masks(*frames, image_hw=HW).classes) == 0
    frames = [[car(150, 300)], [car(150, 340)], [car(150, 300)]]  # IoU 0.5: reversal accepted
    res = struct2depth_align_masks(*frames, image_hw=HW)
    assert res.sources.tolist() == [[0, 0, 0]]
    assert res.ious[0] == pytest.approx([0.5, 0.5])
    frames = [[car(150, 300, cls=3)], [car(150, 310, cls=8)], [car(150, 320, cls=6)]]
    res = struct2depth_align_masks(*frames, image_hw=HW, params=AlignParams(class_confusion=False))
    assert res.classes.tolist() == [8]  # class of frame t
