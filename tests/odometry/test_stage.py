"""The build's VO stage and the trajectory helpers."""

from __future__ import annotations

import numpy as np
import pytest

from kitti_prep.errors import ConfigError, ShapeError
from kitti_prep.geometry.se3 import make_transform, matrix_from_euler
from kitti_prep.odometry.stage import make_vo_stage, trajectory_from_pairs
from kitti_prep.odometry.trajectory import compose_trajectory, relative_motions
from kitti_prep.sample import Frame, PairMotion


def _frame(seq06, images, index, sequence="06", rgb=True, error=None):
    left, right = images[index]
    if rgb:
        left, right = (np.repeat(x[..., None], 3, axis=2) for x in (left, right))
    if error:
        left = right = None
    return Frame(sequence=sequence, index=index, calib=seq06.calib, left=left, right=right, error=error)


def test_vo_stage_sets_motion_where_the_predecessor_was_seen(seq06, seq06_images):
    frames = ([_frame(seq06, seq06_images, i) for i in (20, 21, 22)]
              + [_frame(seq06, seq06_images, 24)]                       # gap: 23 missing
              + [_frame(seq06, seq06_images, 25)]
              + [_frame(seq06, seq06_images, 26, error="truncated PNG")]  # decode failure
              + [_frame(seq06, seq06_images, 27)]
              + [_frame(seq06, seq06_images, 28, sequence="07")])       # a new sequence
    out = list(make_vo_stage()(iter(frames)))
    assert [f.index for f in out] == [20, 21, 22, 24, 25, 26, 27, 28]
    has = [f.motion_from_prev is not None for f in out]
    assert has == [False, True, True, False, True, False, False, False]
    m = out[4].motion_from_prev
    assert isinstance(m, PairMotion) and m.source == "vo" and m.ok
    assert m.T_next_prev[2, 3] == pytest.approx(-1.2, abs=0.05)  # ~1.2 m forward per frame


def test_vo_stage_matches_the_estimator(seq06, seq06_images):
    from kitti_prep.odometry.vo import StereoVO

    out = list(make_vo_stage(seed=3)(iter([_frame(seq06, seq06_images, i) for i in (20, 21)])))
    vo = StereoVO(seq06.calib.K, seq06.calib.baseline, seed=3)
    vo.step(*seq06_images[20])
    direct = vo.step(*seq06_images[21])
    assert np.array_equal(out[1].motion_from_prev.T_next_prev, direct.T_next_prev)


def test_vo_stage_unknown_parameter_lists_the_valid_ones():
    with pytest.raises(ConfigError, match="unknown VO parameter.*features.*valid: seed, fast_threshold"):
        make_vo_stage(features=100)


def _motions(n):
    return [make_transform(matrix_from_euler(np.array([0, 0.01 * i, 0])), [0.1, 0, -1.0 - 0.01 * i])
            for i in range(n)]


def test_compose_and_relative_motions_round_trip():
    steps = np.stack(_motions(6))
    poses = compose_trajectory(steps)
    assert np.allclose(poses[0], np.eye(4))
    assert np.allclose(relative_motions(poses), steps)


def test_trajectory_from_pairs_composes_and_bridges_gaps():
    steps = _motions(4)
    pairs = [None] + [PairMotion(T) for T in steps]
    assert np.allclose(trajectory_from_pairs(range(5), pairs), compose_trajectory(steps))
    # frame 3 missing: the step 2 -> 4 repeats the last motion twice
    poses = trajectory_from_pairs([0, 1, 2, 4], [None, PairMotion(steps[0]), PairMotion(steps[1]), None])
    assert np.allclose(poses[3], compose_trajectory([steps[0], steps[1], steps[1], steps[1]])[-1])


def test_trajectory_from_pairs_rejects_mismatched_lengths():
    with pytest.raises(ShapeError, match="3 indices but 2 motions"):
        trajectory_from_pairs([0, 1, 2], [None, None])
