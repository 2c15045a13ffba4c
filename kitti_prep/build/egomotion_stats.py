"""Statistics of a task's ego-motion for its partial manifest: VO quality and error vs GT."""

from __future__ import annotations

from typing import Any

import numpy as np

from kitti_prep.sample import Triplet


class EgoMotionStats:
    """What a task's triplets say about their ego-motion, summed as they are written.

    Per triplet direction: the VO quality (inliers, RMSE, ok flag; see
    :func:`kitti_prep.shards.egomotion_quality`) and, where the frames have ground-truth poses
    and ``vs_gt`` is on, the translation error ||t_est - t_gt|| (m), the GT distance (m) and the
    rotation error angle(R_est^T R_gt) (deg), reported in the manifest's
    ``info["egomotion_vs_gt"]``.
    """

    def __init__(self, vs_gt: bool = True) -> None:
        self.vs_gt = vs_gt
        self.inliers: list[np.ndarray] = []
        self.rmse: list[np.ndarray] = []
        self.ok: list[np.ndarray] = []
        self.pairs = 0
        self.t_err = 0.0
        self.dist = 0.0
        self.r_err = 0.0

    def add(self, triplet: Triplet) -> None:
        """Count one triplet's VO quality and, where poses exist, its error against them."""
        self.inliers.append(triplet.vo_inliers)
        self.rmse.append(triplet.vo_rmse)
        self.ok.append(triplet.vo_ok)
        if self.vs_gt:
            self._add_vs_gt(triplet)

    def _add_vs_gt(self, triplet: Triplet) -> None:
        from kitti_prep.geometry import invert, rotation_angle

        poses = [f.pose for f in triplet.frames]
        if any(p is None for p in poses) or triplet.T_src_tgt is None:
            return
        for i, src in enumerate((poses[0], poses[2])):
            gt = invert(src) @ poses[1]
            est = np.asarray(triplet.T_src_tgt[i], np.float64)
            self.pairs += 1
            self.t_err += float(np.linalg.norm(est[:3, 3] - gt[:3, 3]))
            self.dist += float(np.linalg.norm(gt[:3, 3]))
            self.r_err += float(np.degrees(rotation_angle(est[:3, :3].T @ gt[:3, :3])))

    def quality(self) -> dict[str, Any]:
        """The VO quality summary of the triplets added
        (:func:`kitti_prep.shards.egomotion_quality`)."""
        from kitti_prep.shards import egomotion_quality

        return egomotion_quality(self.inliers, self.rmse, self.ok)

    def vs_gt_info(self) -> dict[str, Any]:
        """``{"egomotion_vs_gt": {...}}`` for the manifest's ``info``, or ``{}`` without pairs."""
        if not self.pairs:
            return {}
        return {"egomotion_vs_gt": {"pairs": self.pairs, "t_err_sum_m": round(self.t_err, 6),
                                    "gt_dist_sum_m": round(self.dist, 6),
                                    "r_err_sum_deg": round(self.r_err, 6)}}
