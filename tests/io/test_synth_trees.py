"""The readers on trees written by the synthetic generator: the exact synthetic ground truth
(camera poses, timestamps, rig) must come back through the official file formats."""

import numpy as np
import pytest

from kitti_prep.geometry import invert
from kitti_prep.io import flow2015, odometry, raw
from kitti_prep.io.gt import read_disparity, read_flow, read_obj_map
from kitti_prep.synth import generate, load_ground_truth

SIZE = (32, 96)


@pytest.fixture(scope="module")
def synth_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth")
    for split in ("raw", "odometry", "flow2015"):
        generate(split, root / split, frames=4 if split != "flow2015" else 3, sequences=1, size=SIZE,
                 sensor_noise=False)
    return root


def _check_rig(spec, gt):
    np.testing.assert_allclose(spec.calib.K, gt.K, atol=1e-9)
    assert spec.calib.baseline == pytest.approx(gt.baseline, abs=1e-9)
    assert spec.calib.size == tuple(gt.size) == SIZE


def _check_motion(spec, gt, atol):
    for prev, nxt in zip(spec.frames[:-1], spec.frames[1:]):
        mine = invert(nxt.pose) @ prev.pose  # T_next_prev from the reader's poses
        truth = invert(gt.T_world_cam(nxt.index)) @ gt.T_world_cam(prev.index)
        np.testing.assert_allclose(mine, truth, atol=atol)


def test_raw_reader_recovers_synthetic_cam2_motion_from_oxts(synth_root):
    (spec,) = raw.sequences(synth_root / "raw")
    gt = load_ground_truth(synth_root / "raw", "raw", spec.sequence)
    _check_rig(spec, gt)
    _check_motion(spec, gt, atol=1e-6)  # oxts text precision
    assert [f.timestamp_ns for f in spec.frames] == [gt.timestamp_ns(f.index) for f in spec.frames]


def test_odometry_reader_recovers_synthetic_cam2_motion_from_poses(synth_root):
    (spec,) = odometry.sequences(synth_root / "odometry")
    gt = load_ground_truth(synth_root / "odometry", "odometry", spec.sequence)
    assert not spec.grey
    _check_rig(spec, gt)
    _check_motion(spec, gt, atol=1e-8)
    assert [f.timestamp_ns for f in spec.frames] == [gt.timestamp_ns(f.index) for f in spec.frames]


def test_flow2015_reader_on_synthetic_scene_decodes_gt(synth_root):
    (spec,) = flow2015.sequences(synth_root / "flow2015")
    gt = load_ground_truth(synth_root / "flow2015", "flow2015", spec.sequence)
    _check_rig(spec, gt)
    paths = spec.frames[1].gt_paths
    disp, valid = read_disparity(paths["disp_occ_0"])
    truth, truth_valid = gt.disparity(10)
    np.testing.assert_array_equal(valid, truth_valid & (truth < 256))
    np.testing.assert_allclose(disp[valid], truth[valid], atol=1 / 256)  # 1/256 px steps
    flow, fvalid = read_flow(paths["flow_occ"])
    assert flow.shape == SIZE + (2,) and fvalid.any()
    assert read_obj_map(paths["obj_map"]).shape == SIZE
    (mv,) = flow2015.multiview_sequences(synth_root / "flow2015", subsets=["training"])
    assert [f.index for f in mv.frames] == [9, 10, 11]
