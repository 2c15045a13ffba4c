"""Stage ``depth_gt`` (off by default): sparse metric depth of each triplet's frame t in the shard.

For trainers that want sparse depth supervision or a depth metric during training. Per triplet,
the depth of camera 2 at frame t, at native size, in KITTI's encoding (uint16, depth x 256,
0 = none), stored as ``gt/depth_gt`` (docs/shard_format.md) beside ``gt/size`` and
``gt/K_native``. Sources (raw drives only, splits ``raw`` and ``eigen_test``):

- ``source = "velodyne"`` (default): the frame's ``velodyne_points/data/<frame>.bin`` projected
  as monodepth2's ``generate_depth_map(calib_dir, velo, cam=2, vel_depth=True)`` does
  (:func:`kitti_prep.io.velodyne.velodyne_depth_map`, the Eigen ground truth);
- ``source = "annotated"``: the depth benchmark's ``proj_depth/groundtruth/image_02/<frame>.png``
  under ``annotated_root`` (``train/`` or ``val/``, as ``data_depth_annotated.zip`` unpacks),
  copied as stored.

A frame without its scan or PNG keeps no depth (its ``gt/size`` row stays (0, 0)) and the build
prints one line for it. Add it to a pipeline after ``triplets``::

    [[stages]]
    name = "depth_gt"
    source = "velodyne"          # or "annotated", with annotated_root = "/data/depth_annotated"
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from kitti_prep.errors import ConfigError, CorruptFileError, KittiPrepError, ShapeError
from kitti_prep.sample import Frame, Triplet

SOURCES = ("velodyne", "annotated")
NAME = "depth_gt"
"""Key of the map in ``Triplet.gt`` and the dataset ``gt/depth_gt``."""


def _drive_dir(frame: Frame) -> Path:
    left = Path(frame.left_path)
    if left.parent.name != "data" or left.parent.parent.name != "image_02":
        raise ConfigError(f"stage 'depth_gt' reads raw drives (<drive>/image_02/data/), not "
                          f"{left}")
    return left.parents[2]


def _velodyne(frame: Frame, projections: dict) -> np.ndarray:
    from kitti_prep.io.gt import encode_x256
    from kitti_prep.io.velodyne import project_scan, raw_scan_path, read_velodyne, velo_to_image

    drive = _drive_dir(frame)
    if drive.parent not in projections:
        projections[drive.parent] = velo_to_image(drive.parent, cam=2)
    P, size = projections[drive.parent]
    scan = raw_scan_path(drive, frame.index)
    depth = project_scan(read_velodyne(scan), P, size, vel_depth=True)
    return encode_x256(depth, depth > 0, scan, "depth")


def _annotated(frame: Frame, root: Path) -> np.ndarray:
    from kitti_prep.io.depth_annotated import find_annotated_depth
    from kitti_prep.io.images import read_png_unchanged

    path = find_annotated_depth(_drive_dir(frame).name, frame.index, 2, root)
    raw = read_png_unchanged(path)
    if raw.ndim != 2 or raw.dtype != np.uint16:
        raise CorruptFileError(f"{path} is not a KITTI depth PNG (1-channel 16-bit)")
    return raw


def make_depth_gt_stage(ctx: Any, source: str = "velodyne",
                        annotated_root: str | None = None):
    """The ``depth_gt`` stage (module docstring): ``Iterator[Triplet] -> Iterator[Triplet]``.

    Args:
        ctx: the task's :class:`kitti_prep.stages.registry.TaskContext` (its ``warn`` gets one line
            per frame without depth).
        source: ``"velodyne"`` or ``"annotated"``.
        annotated_root: with ``"annotated"``: the folder holding ``train/`` and ``val/``.

    Raises:
        ConfigError: an unknown source, or ``annotated`` without ``annotated_root``.
    """
    if source not in SOURCES:
        raise ConfigError(f"stage 'depth_gt': unknown source {source!r}; choose "
                          f"{' or '.join(SOURCES)}")
    if (source == "annotated") != (annotated_root is not None):
        raise ConfigError("stage 'depth_gt': annotated_root goes with source = \"annotated\" "
                          "(the folder holding train/ and val/ of data_depth_annotated.zip)")
    projections: dict = {}

    def encoded(frame: Frame) -> np.ndarray:
        out = (_velodyne(frame, projections) if source == "velodyne"
               else _annotated(frame, Path(annotated_root)))
        native = (frame.calib_native or frame.calib).size
        if out.shape != tuple(native):
            raise ShapeError(f"depth of {frame.key} is {out.shape[1]}x{out.shape[0]} but its "
                             f"images are {native[1]}x{native[0]}")
        return out

    def depth_gt(triplets: Iterator[Triplet]) -> Iterator[Triplet]:
        for t in triplets:
            frame = t.frames[1]
            try:
                depth = encoded(frame)
            except ConfigError:
                raise
            except KittiPrepError as exc:
                ctx.warn(f"no depth_gt for {frame.key}: {exc}")
                yield t
                continue
            yield replace(t, gt={**(t.gt or {}), NAME: depth})

    return depth_gt
