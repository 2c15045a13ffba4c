"""The build's VO stage: pair motions from stereo visual odometry, one pass per sequence.

Frames arrive decoded at native size, in order, one sequence at a time. Each frame whose
predecessor (same sequence, index - 1) was processed gets ``frame.motion_from_prev``, a
:class:`~kitti_prep.sample.PairMotion` with ``source="vo"``. A new sequence, a gap in the indices,
a frame without pixels (decode failure) or a change of calibration restarts the estimator, so no
motion is ever claimed across a gap. Each frame is converted to grey once and seen once.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator

import numpy as np

from kitti_prep.odometry.trajectory import compose_trajectory
from kitti_prep.odometry.vo import StereoVO, check_params
from kitti_prep.sample import Frame, PairMotion


def make_vo_stage(**params) -> Callable[[Iterator[Frame]], Iterator[Frame]]:
    """Build the stage ``Iterator[Frame] -> Iterator[Frame]`` that runs :class:`StereoVO`.

    Args:
        **params: :class:`StereoVO` parameters (see :data:`kitti_prep.odometry.vo.DEFAULT_PARAMS`).

    Returns:
        The stage; it yields every frame it receives, in order.

    Raises:
        ConfigError: an unknown parameter (the message lists the valid ones).
    """
    check_params(params)

    def vo_stage(frames: Iterator[Frame]) -> Iterator[Frame]:
        vo: StereoVO | None = None
        last: tuple[str, int] | None = None
        calib_key = None
        for frame in frames:
            if frame.error is not None or frame.left is None or frame.right is None:
                last = None  # a gap: nothing is claimed across it
                yield frame
                continue
            key = (frame.calib.baseline, tuple(np.asarray(frame.calib.K, float).ravel()))
            if vo is None or key != calib_key:
                vo = StereoVO(frame.calib.K, frame.calib.baseline, **params)
                calib_key = key
            elif last != (frame.sequence, frame.index - 1):
                vo.reset()
            motion = vo.step(frame.left, frame.right)
            if motion is not None:
                frame.motion_from_prev = motion
            last = (frame.sequence, frame.index)
            yield frame

    return vo_stage


def trajectory_from_pairs(indices: Iterable[int], motions: Iterable[PairMotion | None]) -> np.ndarray:
    """Compose pair results into camera poses ``T_world_cam`` of every listed frame.

    Args:
        indices: frame indices in order (gaps allowed), length N.
        motions: for each frame, its motion from the previous listed frame, or None (the first
            frame, or after a restart); length N.

    Returns:
        Poses (N, 4, 4), float64, the first identity. Where a frame has no motion (after a gap or
        a restart), the last known motion is repeated once per missing step (constant velocity),
        so the trajectory stays continuous; such steps are not trustworthy.
    """
    idx = list(indices)
    mots = list(motions)
    if len(idx) != len(mots):
        from kitti_prep.errors import ShapeError

        raise ShapeError(f"{len(idx)} indices but {len(mots)} motions")
    steps: list[np.ndarray] = []
    last = np.eye(4)
    for i in range(1, len(idx)):
        m = mots[i]
        gap = max(idx[i] - idx[i - 1], 1)
        if m is not None and gap == 1:
            T = np.asarray(m.T_next_prev, dtype=np.float64)
            last = T
        else:
            T = np.linalg.matrix_power(last, gap)
        steps.append(T)
    return compose_trajectory(steps)
