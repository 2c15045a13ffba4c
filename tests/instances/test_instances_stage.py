"""The alignment stage: fills the triplet's instance fields, passes triplets without masks."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from .instance_masks import HW, box, car

from kitti_prep.errors import ConfigError
from kitti_prep.geometry import make_transform, matrix_from_euler
from kitti_prep.instances.stage import make_align_stage
from kitti_prep.sample import Frame, InstanceMask, StereoCalib, Triplet

K = np.array([[721.5, 0, 609.6], [0, 721.5, 172.9], [0, 0, 1]])
CALIB = StereoCalib(K=K, baseline=0.54, size=HW)


def _triplet(masks, T=None, vo_ok=(True, True)):
    frames = tuple(Frame("seq", 10 + i, CALIB, left=np.zeros((*HW, 3), np.uint8), masks=m)
                   for i, m in enumerate(masks))
    tri = Triplet(frames=frames, T_src_tgt=T)
    tri.vo_ok = np.array(vo_ok)
    return tri


def test_instances_stage_fills_the_triplet_fields():
    masks = [[car(100, 100 + 10 * t), car(200, 600, cls=1), car(250, 900, score=0.2)]
             for t in range(3)]
    (out,) = list(make_align_stage()(iter([_triplet(masks)])))
    assert out.instances.shape == (3, *HW) and out.instances.dtype == np.uint8
    assert out.instance_class.tolist() == [3] and out.instance_class.dtype == np.int16
    assert out.instance_score.tolist() == pytest.approx([0.9])
    for f in range(3):
        assert np.array_equal(out.instances[f] == 1, masks[f][0].mask)
    assert out.info["instances"]["class"] == 3 and out.info["instances"]["score"] == 3
    assert all(isinstance(v, int) for v in out.info["instances"].values())
    assert len(out.info["instance_ious"]) == 1


def test_instances_stage_passes_triplets_without_masks():
    stage = make_align_stage(score_min=0.3)
    (out,) = list(stage(iter([_triplet([[car(100, 100)], None, [car(100, 100)]])])))
    assert out.instances.shape == (3, *HW) and not out.instances.any()
    assert out.instance_class.shape == (0,) and out.instance_score.shape == (0,)
    assert out.info["instances"] == {"no masks": 1}


def test_instances_stage_compensates_rotation_only_where_vo_is_trusted():
    T = np.stack([make_transform(matrix_from_euler([0, np.deg2rad(-6), 0]), np.zeros(3)),
                  make_transform(matrix_from_euler([0, np.deg2rad(6), 0]), np.zeros(3))])
    at_t = box(150, 600, 40, 60)
    warped = [cv2.warpPerspective(at_t.astype(np.uint8), K @ T[s, :3, :3] @ np.linalg.inv(K),
                                  (HW[1], HW[0]), flags=cv2.INTER_NEAREST).astype(bool)
              for s in range(2)]
    masks = [[InstanceMask(warped[0], 3, 0.9)], [InstanceMask(at_t, 3, 0.9)],
             [InstanceMask(warped[1], 3, 0.9)]]
    stage = make_align_stage(predicted_candidates=False)  # the compensation alone
    (ok,) = list(stage(iter([_triplet(masks, T)])))
    assert ok.instance_class.tolist() == [3]
    (bad,) = list(stage(iter([_triplet(masks, T, vo_ok=(True, False))])))
    assert bad.instance_class.tolist() == [] and bad.info["instances"]["unmatched"] == 1
    (nan,) = list(stage(iter([_triplet(masks, np.full((2, 4, 4), np.nan))])))
    assert nan.instance_class.tolist() == []


def test_instances_stage_unknown_parameter():
    with pytest.raises(ConfigError, match=r"unknown parameter\(s\) iou_min; valid: classes"):
        make_align_stage(iou_min=0.5)
