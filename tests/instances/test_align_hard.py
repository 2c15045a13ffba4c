"""The four ways the alignment used to lose or confuse fast and occluded vehicles, each on a
hand-made mask sequence: a fast car, a sliver of a car hidden by a crossing one, the occlusion
order of a large far vehicle, and a neighbour that a fast car must not take."""

from __future__ import annotations

import numpy as np
import pytest
from .instance_masks import HW, box, car

from kitti_prep.errors import ConfigError
from kitti_prep.instances.align import AlignParams, align_triplet
from kitti_prep.instances.crops import make_inst
from kitti_prep.instances.occlusion import nearer_of
from kitti_prep.sample import InstanceMask


def test_align_fast_car_with_a_tiny_iou_is_matched_by_its_predicted_motion():
    # a small car at 52 px/frame, masks 1-2 px off in size: IoU 0.07 with its own next mask,
    # under iou_low, so no IoU candidate exists on either side
    frames = [[car(149, 247, h=42, w=62)], [car(150, 300, h=40, w=60)],
              [car(151, 353, h=38, w=58)]]
    res = align_triplet(*frames, image_hw=HW)
    assert res.sources.tolist() == [[0, 0, 0]]
    assert res.ious.max() < AlignParams().iou_low
    off = align_triplet(*frames, image_hw=HW, params=AlignParams(predicted_candidates=False))
    assert len(off.classes) == 0 and off.dropped["unmatched"] == 1


def test_align_sliver_of_a_car_hidden_by_a_crossing_car_is_kept():
    # far car A (rows 150-199) drives right 20 px/frame; near car B (rows 140-229) drives left
    # 140 px/frame and at t hides all of A but a 10 px strip (IoU 0.067 and 0 with A's masks of
    # t-1 and t+1); A's predicted masks fit the strip once B's pixels are not counted
    def a(u, visible_to=None):
        m = box(150, u, 50, 150)
        if visible_to is not None:
            m[:, visible_to:] = False
        return InstanceMask(m, 3, 0.9)

    def b(u):
        return car(140, u, h=90, w=150, score=0.95)

    frames = [[a(420), b(590)], [b(450), a(440, visible_to=450)], [a(460), b(310)]]
    res = align_triplet(*frames, image_hw=HW)
    assert sorted(res.sources.tolist()) == [[0, 1, 0], [1, 0, 1]]
    a_id = res.sources[:, 1].tolist().index(1)
    assert res.ious[a_id].max() < AlignParams().iou_low
    off = align_triplet(*frames, image_hw=HW, params=AlignParams(predicted_candidates=False))
    assert 1 not in off.sources[:, 1].tolist()


def _far_bus_and_near_car():
    """A large far vehicle F (rows 150-259) at 40 px/frame; at t+1 a smaller nearer car N
    (rows 140-239, bottom edge higher than F's) covers F's upper right, so F keeps an L shape
    whose centre stops (motion 40 px, then 0.5 px and 20 px down)."""
    def f(u, hidden=None):
        m = box(150, u, 110, 220)
        if hidden is not None:
            m &= ~hidden
        return InstanceMask(m, 6, 0.9)

    n_next = box(140, 420, 100, 200)
    frames = [[f(300), InstanceMask(box(140, 820, 100, 200), 3, 0.9)],
              [f(340), InstanceMask(box(140, 620, 100, 200), 3, 0.9)],
              [f(380, hidden=n_next), InstanceMask(n_next, 3, 0.9)]]
    return frames


def test_occlusion_order_from_the_outline_holds_when_the_far_vehicle_is_lower():
    frames = _far_bus_and_near_car()
    far = make_inst(0, 6, 0.9, frames[2][0].mask)
    near = make_inst(1, 3, 0.9, frames[2][1].mask)
    assert far.y1 > near.y1  # the farther vehicle's bottom edge is the lower one
    assert nearer_of(far, near, "outline") is near
    assert nearer_of(near, far, "outline") is near
    assert nearer_of(far, near, "bottom") is far


def test_align_far_vehicle_covered_by_a_nearer_car_keeps_its_free_edges():
    frames = _far_bus_and_near_car()
    res = align_triplet(*frames, image_hw=HW)
    assert [0, 0, 0] in res.sources.tolist()
    assert res.ious[res.sources.tolist().index([0, 0, 0])].min() < AlignParams().iou_high
    bottom = align_triplet(*frames, image_hw=HW, params=AlignParams(occlusion_order="bottom"))
    assert [0, 0, 0] not in bottom.sources.tolist()


def test_align_fast_car_does_not_take_a_neighbour_whose_edge_moves_like_it():
    # fast car X: 50 px/frame, IoU 0.33 with its mask of t-1; its detection at t+1 is missing;
    # there a larger car Y overlaps X's mask of t (IoU 0.375) with its right edge 50 px right of
    # X's, and a nearer car Z covers Y's left side, so Y's right edge counts as the one that
    # moves with Y: the edge check agrees by coincidence
    def x(u):
        return car(150, u, h=60, w=100)

    frames = [[x(300)], [x(350)], [car(135, 300, h=80, w=200), car(160, 200, h=80, w=99)]]
    old = align_triplet(*frames, image_hw=HW, params=AlignParams(predicted_candidates=False,
                                                                  occlusion_order="bottom"))
    assert old.sources.tolist() == [[0, 0, 0]]  # the wrong partner: Y's mask at t+1
    res = align_triplet(*frames, image_hw=HW)
    assert len(res.classes) == 0 and res.dropped["motion"] == 1


def test_align_new_params_errors():
    with pytest.raises(ConfigError, match=r"fit_min must be in \(0, 1\], got 0.0"):
        AlignParams(fit_min=0.0)
    with pytest.raises(ConfigError, match=r"max_step_frac must be in \(0, 1\], got 2.0"):
        AlignParams(max_step_frac=2.0)
    with pytest.raises(ConfigError, match="occlusion_order must be one of outline, bottom, got 'depth'"):
        AlignParams(occlusion_order="depth")
    with pytest.raises(ConfigError, match="predicted_candidates must be true or false, got 1"):
        AlignParams.from_dict({"predicted_candidates": 1})
    assert AlignParams.from_dict({"fit_min": 1, "occlusion_order": "bottom"}).fit_min == 1.0


def _car_and_neighbour(own_prev: tuple[int, int]):
    """Car A drives left 50 px/frame (t: columns 300-399, t+1: 250-349, IoU 0.33); at t-1 a
    neighbour B (columns 400-499, IoU 0 with A at t) comes first, then a mask of columns
    ``own_prev`` (start, width). B moved by the step it makes with A's mask of t+1 fits A at t
    (0.6 on both sides), and the centre motions through B agree (-100, then -50 px)."""
    u, w = own_prev
    return [[car(150, 400, h=50, w=100), car(150, u, h=50, w=w)],
            [car(150, 300, h=50, w=100)], [car(150, 250, h=50, w=100)]]


def test_align_partly_hidden_car_does_not_take_a_neighbour_while_its_own_mask_is_left():
    # A's own mask of t-1 is its visible left part, columns 360-389 (IoU 0.3 with t, centre
    # motion -25 then -50 px: it moves like A), which misjudges A's step, so A's own triplet
    # does not fit and B's does; the fit alone must not give A the neighbour (A is dropped)
    res = align_triplet(*_car_and_neighbour((360, 30)), image_hw=HW)
    assert len(res.classes) == 0 and res.dropped["motion"] == 1


def test_align_fast_car_keeps_its_fitting_mask_over_a_mask_that_does_not_move_like_it():
    # the same triplet with B as A's own mask of t-1 (100 px, then 50 px): the mask left over,
    # columns 345-374 (IoU 0.3 with t), moves -10 then -50 px, unlike A (a spurious mask, or a
    # parked car whose detection at t is missing), and does not count
    res = align_triplet(*_car_and_neighbour((345, 30)), image_hw=HW)
    assert res.sources.tolist() == [[0, 0, 0]]
    assert res.ious[0, 0] < AlignParams().iou_low


def test_align_parked_car_between_two_occluders_is_kept_by_a_still_step():
    # parked car A (columns 200-399) between two nearer cars: the left one uncovers it (A shows
    # columns 380-399, 200-399, 307-385), the right one covers it from column 386 at t+1, so A's
    # mask of t+1 is cut on both sides: its centre step (-22 px) misplaces A's mask of t-1 (fit
    # 0.48), and A used to take the left car's mask of t-1; the still step fits both sides and
    # maps A's mask of t-1 onto its mask of t+1
    def a(lo, hi):
        m = box(150, 200, 50, 200)
        m[:, :lo] = False
        m[:, hi:] = False
        return InstanceMask(m, 3, 0.9)

    def near(u, w=150):
        return car(140, u, h=90, w=w, score=0.95)

    frames = [[a(380, 400), near(180, 200), near(700)], [a(200, 400), near(0, 200), near(540)],
              [a(307, 386), near(107, 200), near(386)]]
    res = align_triplet(*frames, image_hw=HW)
    assert [0, 0, 0] in res.sources.tolist()
    assert res.ious[res.sources.tolist().index([0, 0, 0])].max() < AlignParams().iou_high
    assert all(s[0] == 0 for s in res.sources.tolist() if s[1] == 0)


def test_align_still_step_is_refused_when_the_outer_masks_do_not_agree():
    # the same kind of parked car, its masks of t-1 (columns 370-399) and t+1 (305-339) disjoint:
    # nothing of the outer frames says it stands still (t's mask would fit either step), so
    # the still step is not tried and the car, without a solid IoU on either side, is dropped
    def a(lo, hi):
        m = box(150, 300, 50, 100)
        m[:, :lo] = False
        m[:, hi:] = False
        return InstanceMask(m, 3, 0.9)

    def near(u):
        return car(140, u, h=90, w=150, score=0.95)

    frames = [[a(370, 400), near(220), near(500)], [a(310, 400), near(160), near(420)],
              [a(305, 340), near(155), near(340)]]
    res = align_triplet(*frames, image_hw=HW)
    assert 0 not in res.sources[:, 1].tolist() and res.dropped["motion"] == 1
