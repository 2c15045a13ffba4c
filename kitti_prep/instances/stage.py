"""The pipeline stage that aligns each triplet's instance masks (native size, before resizing)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from kitti_prep.instances.align import align_triplet
from kitti_prep.instances.params import AlignParams
from kitti_prep.sample import Triplet

__all__ = ["make_align_stage"]


def _native_hw(triplet: Triplet) -> tuple[int, int]:
    left = triplet.frames[1].left
    if left is not None:
        return int(left.shape[0]), int(left.shape[1])
    return tuple(int(v) for v in triplet.frames[1].calib.size)


def make_align_stage(**params: Any) -> Callable[[Iterator[Triplet]], Iterator[Triplet]]:
    """Make the stage that fills the instance fields of native-size triplets.

    For each triplet whose three frames carry ``masks`` (native size, from the decode stage), it
    runs :func:`kitti_prep.instances.align.align_triplet` with the frames' masks, the triplet's
    ``T_src_tgt`` (only directions with ``vo_ok``) and frame t's native ``K``, and sets
    ``instances`` (3, H, W) uint8, ``instance_class`` (M,) int16, ``instance_score`` (M,) float32
    and ``info["instances"]`` = the drop counts per rule (``{rule: n}``, see
    :data:`kitti_prep.instances.align.DROP_RULES`), plus ``info["instance_ious"]`` ((M, 2) list:
    IoU with t-1 and t+1 per id). A triplet where any frame has ``masks=None`` gets an all-zero
    label map, no ids and ``info["instances"] = {"no masks": 1}``.

    Args:
        **params: :class:`kitti_prep.instances.params.AlignParams` fields (pipeline TOML table).

    Returns:
        A function from an iterator of triplets to an iterator of the same triplets, filled in.

    Raises:
        ConfigError: an unknown parameter (listing the valid ones) or a bad value.
    """
    align_params = AlignParams.from_dict(params)

    def instances_stage(triplets: Iterator[Triplet]) -> Iterator[Triplet]:
        for tri in triplets:
            hw = _native_hw(tri)
            if any(f.masks is None for f in tri.frames):
                tri.instances = np.zeros((3, *hw), np.uint8)
                tri.instance_class = np.zeros(0, np.int16)
                tri.instance_score = np.zeros(0, np.float32)
                tri.info["instances"] = {"no masks": 1}
                yield tri
                continue
            T = None
            if tri.T_src_tgt is not None:
                T = np.array(tri.T_src_tgt, np.float64)
                ok = np.asarray(tri.vo_ok, bool)
                for s in range(2):
                    if not ok[s] or not np.all(np.isfinite(T[s])):
                        T[s] = np.eye(4)  # untrusted direction: no compensation
            res = align_triplet(tri.frames[0].masks, tri.frames[1].masks, tri.frames[2].masks,
                                image_hw=hw, params=align_params, T_src_tgt=T,
                                K=tri.frames[1].calib.K)
            tri.instances = res.labels
            tri.instance_class = res.classes
            tri.instance_score = res.scores
            tri.info["instances"] = dict(res.dropped)
            tri.info["instance_ious"] = res.ious.round(4).tolist()
            yield tri

    return instances_stage
