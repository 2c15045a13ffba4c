"""Stereo visual odometry (libviso2-style, OpenCV inside, arrays outside) and the odometry metric.

The names in ``__all__`` are importable from here (``from kitti_prep.odometry import StereoVO``);
each is imported from its module on first use, so importing the package stays light.

Modules:

- :mod:`~kitti_prep.odometry.vo`: ``StereoVO(K, baseline, **params).step(left, right) -> PairMotion | None``
- :mod:`~kitti_prep.odometry.features`: bucketed FAST corners
- :mod:`~kitti_prep.odometry.matching`: sub-pixel stereo and temporal matching (pyramidal LK)
- :mod:`~kitti_prep.odometry.pose`: stereo RANSAC, Gauss-Newton, two-view stereo bundle adjustment
- :mod:`~kitti_prep.odometry.stage`: ``make_vo_stage(**params)`` for the build, ``trajectory_from_pairs``
- :mod:`~kitti_prep.odometry.trajectory`: pose files with or without an index column, composing motions
- :mod:`~kitti_prep.odometry.metric`: KITTI devkit rule, short-segment rule, ATE/RPE, alignments
"""

from kitti_prep.lazy import lazy_exports

_EXPORTS = {
    "StereoVO": "kitti_prep.odometry.vo",
    "DEFAULT_PARAMS": "kitti_prep.odometry.vo",
    "make_vo_stage": "kitti_prep.odometry.stage",
    "trajectory_from_pairs": "kitti_prep.odometry.stage",
    "read_trajectory": "kitti_prep.odometry.trajectory",
    "write_trajectory": "kitti_prep.odometry.trajectory",
    "compose_trajectory": "kitti_prep.odometry.trajectory",
    "relative_motions": "kitti_prep.odometry.trajectory",
    "OdometryMetrics": "kitti_prep.odometry.metric",
    "evaluate_trajectory": "kitti_prep.odometry.metric",
    "segment_errors": "kitti_prep.odometry.metric",
    "align_trajectory": "kitti_prep.odometry.metric",
    "trajectory_distances": "kitti_prep.odometry.metric",
    "DEVKIT_LENGTHS": "kitti_prep.odometry.metric",
    "SHORT_LENGTHS": "kitti_prep.odometry.metric",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, globals(), _EXPORTS)
