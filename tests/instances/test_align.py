"""Temporal alignment: one hand-built mask sequence per rule, area rescaling, bad inputs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from .instance_masks import HW, box, car, ids_by_source

from kitti_prep.errors import ConfigError, MaskError, ShapeError
from kitti_prep.geometry import make_transform, matrix_from_euler
from kitti_prep.instances.align import AlignParams, align_triplet, motion_agrees
from kitti_prep.sample import InstanceMask


def test_align_steady_cars_get_one_id_in_all_three_frames():
    frames = [[car(100, 100 + 10 * t), car(200, 700 - 8 * t, h=80, w=160, cls=8, score=0.7)]
              for t in range(3)]
    res = align_triplet(*frames, image_hw=HW)
    assert res.labels.shape == (3, *HW) and res.labels.dtype == np.uint8
    # id 1 is the larger object (the truck, area 12800 at t), id 2 the car
    assert res.sources.tolist() == [[1, 1, 1], [0, 0, 0]]
    assert res.classes.tolist() == [8, 3] and res.classes.dtype == np.int16
    assert res.scores.tolist() == pytest.approx([0.7, 0.9]) and res.scores.dtype == np.float32
    for f in range(3):
        assert np.array_equal(res.labels[f] == 1, frames[f][1].mask)
        assert np.array_equal(res.labels[f] == 2, frames[f][0].mask)
    assert res.ious[1] == pytest.approx([110 / 130, 110 / 130])  # 10 px shift of a 120 px box
    assert sum(res.dropped.values()) == 0


def test_align_occluded_object_accepted_by_consistent_motion():
    # the car moves 30 px/frame to the right; at t-1 a pole hides its front 40 %, so IoU(t-1, t)
    # is low (0.28) but the visible centre still moves right at a similar speed (54 vs 30 px)
    prev = np.zeros(HW, bool)
    prev[100:160, 130:130 + 72] = True
    frames = [[InstanceMask(prev, 3, 0.9)], [car(100, 160)], [car(100, 190)]]
    params = AlignParams()
    res = align_triplet(*frames, image_hw=HW, params=params)
    assert res.ious[0, 0] < params.iou_high
    assert res.sources.tolist() == [[0, 0, 0]]
    assert res.dropped["motion"] == 0


def test_align_object_hidden_by_a_nearer_car_is_tested_on_its_free_edge():
    # a far car (bottom at row 199) drives right 60 px/frame; a near oncoming car (bottom at row
    # 259) covers its front at t+1, so the visible centre moves 60 then 10 px; its rear edge
    # moves 60 and 60 px
    def far(u0, u1):
        return InstanceMask(box(150, u0, 50, u1 - u0), 3, 0.9)

    frames = [[far(300, 450), car(140, 550, h=120, w=200)],
              [far(360, 510), car(140, 510, h=120, w=200)],
              [far(420, 470), car(140, 470, h=120, w=200)]]
    res = align_triplet(*frames, image_hw=HW)
    assert sorted(res.sources.tolist()) == [[0, 0, 0], [1, 1, 1]]
    assert res.ious[res.sources[:, 1].tolist().index(0), 1] < AlignParams().iou_high
    # the reference points alone (without the predicted-motion candidates)
    def only(reference):
        params = AlignParams(motion_reference=reference, predicted_candidates=False)
        return align_triplet(*frames, image_hw=HW, params=params)

    assert sorted(only("occlusion").sources.tolist()) == [[0, 0, 0], [1, 1, 1]]
    naive = only("centre")
    assert naive.sources.tolist() == [[1, 1, 1]] and naive.dropped["motion"] == 1
    assert only("border").dropped["motion"] == 1  # no image border involved
    assert len(only("edges").classes) == 2


def test_align_fast_object_low_iou_accepted_and_reversal_rejected():
    fast = [[car(150, 300)], [car(150, 380)], [car(150, 455)]]  # ~80 px/frame: IoU 0.2, 0.25
    res = align_triplet(*fast, image_hw=HW)
    assert res.sources.tolist() == [[0, 0, 0]]
    assert res.ious.max() < AlignParams().iou_high
    # the same low-IoU partners, but the t+1 mask lies back where t-1 was: no consistent motion
    back = [[car(150, 300)], [car(150, 380)], [car(150, 300)]]
    res = align_triplet(*back, image_hw=HW)
    assert len(res.classes) == 0 and res.dropped["motion"] == 1
    # a high IoU match needs no motion check
    slow_back = [[car(150, 300)], [car(150, 310)], [car(150, 300)]]
    assert len(align_triplet(*slow_back, image_hw=HW).classes) == 1


def test_align_object_leaving_the_view_is_tested_on_its_inner_edge():
    # a near car grows x1.5 per frame and slides out at the right border: its left edge moves
    # +50 px per frame, but the visible centre slows down (71 then 25 px) as it is cut off
    frames = [[car(200, 1000, h=60, w=150)], [car(190, 1050, h=90, w=225)],
              [car(175, 1100, h=135, w=337)]]
    res = align_triplet(*frames, image_hw=HW)
    assert res.sources.tolist() == [[0, 0, 0]] and res.ious[0, 0] < AlignParams().iou_high
    naive = align_triplet(*frames, image_hw=HW, params=AlignParams(motion_reference="centre",
                                                                   predicted_candidates=False))
    assert len(naive.classes) == 0 and naive.dropped["motion"] == 1


def test_align_two_crossing_cars_keep_their_identity():
    # A drives right, B drives left; at t they overlap (B in front), at t-1/t+1 they are apart
    def a(u):
        return car(150, u, h=70, w=140, score=0.95)

    def b(u):
        return car(160, u, h=70, w=140, score=0.85)

    frames = [[a(400), b(620)], [b(530), a(470)], [a(540), b(440)]]
    # on plain IoU, A at t overlaps B at t+1 more (0.51) than itself (0.33): the assignment
    # swaps them and the motion check rejects both
    plain = align_triplet(*frames, image_hw=HW, params=AlignParams(
        motion_prediction=False, predicted_candidates=False))
    assert len(plain.classes) == 0 and plain.dropped["motion"] == 2
    res = align_triplet(*frames, image_hw=HW)
    assert len(res.classes) == 2
    assert ids_by_source(res, 0) == {0: ids_by_source(res, 1)[1], 1: ids_by_source(res, 1)[0]}
    assert ids_by_source(res, 2) == {0: ids_by_source(res, 1)[1], 1: ids_by_source(res, 1)[0]}
    scores = dict(zip(res.sources[:, 1].tolist(), res.scores.tolist()))
    assert scores == {1: pytest.approx(0.95), 0: pytest.approx(0.85)}


def test_align_object_entering_and_leaving_the_view_gets_no_id():
    entering = [[car(100, 100)], [car(100, 110), car(120, 1200, w=42)],
                [car(100, 120), car(120, 1170, w=72)]]
    leaving = [[car(100, 100), car(200, 5)], [car(100, 110), car(200, -30, w=120)], [car(100, 120)]]
    for frames in (entering, leaving):
        res = align_triplet(*frames, image_hw=HW)
        assert res.sources[:, 1].tolist() == [0]
        assert res.dropped["unmatched"] == 1


def test_align_class_confusion_allowance():
    # a van seen as car, truck, car: one object; the majority class wins
    frames = [[car(120, 400, cls=3)], [car(120, 405, cls=8)], [car(120, 410, cls=3)]]
    res = align_triplet(*frames, image_hw=HW)
    assert res.classes.tolist() == [3]
    strict = align_triplet(*frames, image_hw=HW, params=AlignParams(class_confusion=False))
    assert len(strict.classes) == 0 and strict.dropped["unmatched"] == 1


def test_align_class_confusion_prefers_the_same_class_at_similar_overlap():
    # a car at t overlaps a truck and a car of t-1 equally; the same-class partner is chosen
    prev = [car(100, 380, cls=8), car(100, 420, cls=3)]
    frames = [prev, [car(100, 400, cls=3)], [car(100, 400, cls=3)]]
    res = align_triplet(*frames, image_hw=HW)
    assert res.sources.tolist() == [[1, 0, 0]]


def test_align_person_and_other_classes_ignored():
    frames = [[car(100, 100, cls=1), car(200, 500, cls=2), car(250, 800)] for _ in range(3)]
    res = align_triplet(*frames, image_hw=HW)
    assert res.sources[:, 1].tolist() == [2]
    assert res.dropped["class"] == 6
    person = align_triplet(*frames, image_hw=HW, params=AlignParams(classes=(1,)))
    assert person.classes.tolist() == [1]


def test_align_low_score_dropped():
    frames = [[car(100, 100, score=0.49), car(200, 500, score=0.5)] for _ in range(3)]
    res = align_triplet(*frames, image_hw=HW)
    assert res.sources[:, 1].tolist() == [1] and res.dropped["score"] == 3
    lenient = align_triplet(*frames, image_hw=HW, params=AlignParams(score_min=0.3))
    assert len(lenient.classes) == 2


def test_align_small_masks_dropped_with_area_rescaled_to_the_image():
    params = AlignParams()
    assert params.min_area_for((512, 1392)) == pytest.approx(400)
    assert params.min_area_for((375, 1242)) == pytest.approx(400 * 375 * 1242 / (512 * 1392))
    assert params.min_area_for((375, 1242)) == pytest.approx(261.4, abs=0.05)
    # 262 px is kept at 375 x 1242, 261 px is not
    for area, kept in ((262, 1), (261, 0)):
        frames = [[InstanceMask(box(100, 100, 1, area), 3, 0.9)] for _ in range(3)]
        res = align_triplet(*frames, image_hw=HW)
        assert len(res.classes) == kept and res.dropped["area"] == 3 * (1 - kept)
    # at the paper's 512 x 1392 the same rule is 400 px
    for area, kept in ((400, 1), (399, 0)):
        frames = [[InstanceMask(box(100, 100, 1, area, (512, 1392)), 3, 0.9)] for _ in range(3)]
        assert len(align_triplet(*frames, image_hw=(512, 1392)).classes) == kept


def test_align_empty_mask_counts_as_too_small():
    frames = [[InstanceMask(np.zeros(HW, bool), 3, 0.9)] for _ in range(3)]
    res = align_triplet(*frames, image_hw=HW)
    assert len(res.classes) == 0 and res.dropped["area"] == 3


def test_align_ids_ordered_by_area_and_the_larger_owns_overlaps():
    small, big = car(100, 300, h=40, w=60), car(110, 320, h=80, w=160)
    frames = [[small, big]] * 3
    res = align_triplet(*frames, image_hw=HW)
    assert res.sources[:, 1].tolist() == [1, 0]
    assert np.array_equal(res.labels[1] == 1, big.mask)
    assert np.array_equal(res.labels[1] == 2, small.mask & ~big.mask)


def test_align_is_one_optimal_assignment_not_greedy():
    # P0 overlaps C1 (IoU 0.38) more than its own C0 (0.29); P1 overlaps only C1 (0.25): taking
    # the best partner first would leave P1 alone, the optimal assignment keeps both cars
    def c(u):
        return car(100, 400 + u, w=100)

    frames = [[c(55), c(160)], [c(0), c(100)], [c(-30), c(68)]]
    res = align_triplet(*frames, image_hw=HW)
    assert sorted(res.sources.tolist()) == [[0, 0, 0], [1, 1, 1]]


def _rotated(mask: np.ndarray, H_src_t: np.ndarray) -> np.ndarray:
    """What camera src sees of a static mask at infinity: warp t's pixels by x_src = H x_t."""
    return cv2.warpPerspective(mask.astype(np.uint8), H_src_t, (HW[1], HW[0]),
                               flags=cv2.INTER_NEAREST).astype(bool)


def test_align_rotation_compensation_keeps_matches_of_a_turning_camera():
    K = np.array([[721.5, 0, 609.6], [0, 721.5, 172.9], [0, 0, 1]])
    # camera turns 6 deg per frame about its y axis: a distant car shifts ~76 px per frame,
    # more than its width, so without compensation its masks do not overlap at all
    T = np.stack([make_transform(matrix_from_euler([0, np.deg2rad(-6), 0]), np.zeros(3)),
                  make_transform(matrix_from_euler([0, np.deg2rad(6), 0]), np.zeros(3))])
    at_t = box(150, 600, 40, 60)
    masks = [_rotated(at_t, K @ T[0, :3, :3] @ np.linalg.inv(K)), at_t,
             _rotated(at_t, K @ T[1, :3, :3] @ np.linalg.inv(K))]
    frames = [[InstanceMask(m, 3, 0.9)] for m in masks]
    no_prediction = AlignParams(predicted_candidates=False)
    plain = align_triplet(*frames, image_hw=HW, params=no_prediction)
    assert len(plain.classes) == 0 and plain.dropped["unmatched"] == 1
    # a constant image motion is also what a fast car does: the predicted candidates find it
    fast = align_triplet(*frames, image_hw=HW)
    assert fast.sources.tolist() == [[0, 0, 0]] and fast.ious.max() == 0
    res = align_triplet(*frames, image_hw=HW, T_src_tgt=T, K=K)
    assert res.sources.tolist() == [[0, 0, 0]]
    assert res.ious.min() > 0.9
    # the labels are painted from the original (unwarped) masks
    assert np.array_equal(res.labels[0] == 1, masks[0])
    off = align_triplet(*frames, image_hw=HW, T_src_tgt=T, K=K,
                        params=AlignParams(compensate_rotation=False, predicted_candidates=False))
    assert len(off.classes) == 0


def test_align_no_detections():
    res = align_triplet([], [], [], image_hw=HW)
    assert res.labels.shape == (3, *HW) and not res.labels.any()
    assert res.classes.shape == (0,) and res.ious.shape == (0, 2) and res.sources.shape == (0, 3)


def test_motion_agrees_direction_ratio_and_small_motions():
    p = AlignParams(max_angle_deg=30, max_speed_ratio=2, min_motion_px=4)
    c = np.zeros(2)
    assert motion_agrees(c - [10, 0], c, c + [10, 5], p)            # 26.6 deg
    assert not motion_agrees(c - [10, 0], c, c + [10, 7], p)        # 35 deg
    assert motion_agrees(c - [10, 0], c, c + [19.9, 0], p)
    assert not motion_agrees(c - [10, 0], c, c + [20.1, 0], p)      # ratio > 2
    assert motion_agrees(c - [2, 0], c, c + [0, -3], p)              # both below 4 px
    assert motion_agrees(c - [1, 0], c, c + [0, 7.9], p)             # 7.9 / 4 < 2, no direction
    assert not motion_agrees(c - [1, 0], c, c + [0, 8.1], p)


def test_align_bad_inputs():
    good = [car(100, 100)]
    with pytest.raises(MaskError, match=r"mask #0 of frame t\+1 has shape \(10, 10\), the image is 375x1242"):
        align_triplet(good, good, [InstanceMask(np.zeros((10, 10), bool), 3, 0.9)], image_hw=HW)
    with pytest.raises(ShapeError, match="image_hw must be a positive"):
        align_triplet(good, good, good, image_hw=(0, 5))
    with pytest.raises(ShapeError, match=r"T_src_tgt must have shape \(2, 4, 4\)"):
        align_triplet(good, good, good, image_hw=HW, T_src_tgt=np.eye(4), K=np.eye(3))
    with pytest.raises(ShapeError, match=r"K must have shape \(3, 3\)"):
        align_triplet(good, good, good, image_hw=HW, T_src_tgt=np.stack([np.eye(4)] * 2),
                      K=np.eye(4))


def test_align_params_from_dict_and_errors():
    p = AlignParams.from_dict({"score_min": 0.3, "classes": [3], "iou_low": 0.2,
                               "class_confusion": False})
    assert (p.score_min, p.classes, p.iou_low, p.class_confusion) == (0.3, (3,), 0.2, False)
    assert AlignParams.from_dict(None) == AlignParams()
    import tomllib

    table = tomllib.loads("score_min = 0.6\nclasses = [3, 8]\nmin_area_ref_hw = [512, 1392]\n"
                          "max_angle_deg = 25\ncompensate_rotation = false\n")
    p = AlignParams.from_dict(table)
    assert (p.score_min, p.classes, p.min_area_ref_hw, p.max_angle_deg, p.compensate_rotation) == \
        (0.6, (3, 8), (512, 1392), 25.0, False)
    with pytest.raises(ConfigError, match=r"unknown parameter\(s\) iou, scor; valid: classes, "
                                          r"score_min, min_area_px"):
        AlignParams.from_dict({"iou": 0.5, "scor": 1})
    for bad, message in [({"score_min": 2}, r"score_min must be in \[0, 1\]"),
                         ({"iou_low": 0.6, "iou_high": 0.5}, "need 0 < iou_low <= iou_high <= 1"),
                         ({"classes": []}, "classes must be positive COCO category ids"),
                         ({"classes": "car"}, "classes must be a list of integers"),
                         ({"max_speed_ratio": 0.5}, "max_speed_ratio must be >= 1"),
                         ({"max_angle_deg": 200}, r"max_angle_deg must be in \[0, 180\]"),
                         ({"min_motion_px": 0}, "min_motion_px must be > 0"),
                         ({"min_area_px": -1}, "min_area_px must be >= 0"),
                         ({"min_area_ref_hw": [0, 5]}, "min_area_ref_hw must be a positive"),
                         ({"confusion_penalty": -1}, "confusion_penalty must be >= 0"),
                         ({"motion_reference": "middle"}, "motion_reference must be one of centre, border, occlusion, edges"),
                         ({"motion_prediction": 1}, "motion_prediction must be true or false"),
                         ({"class_confusion": "yes"}, "class_confusion must be true or false"),
                         ({"iou_high": "high"}, "iou_high must be a number")]:
        with pytest.raises(ConfigError, match=message):
            AlignParams.from_dict(bad)
