"""Write synthetic sequences in the KITTI tracking layout (training subset, with 3D box labels).

::

    <out>/training/image_02/SSSS/NNNNNN.png   left colour (rectified cam 2)
    <out>/training/image_03/SSSS/NNNNNN.png   right colour (rectified cam 3)
    <out>/training/calib/SSSS.txt             P0: .. P3:, R0_rect:, Tr_velo_to_cam:, Tr_imu_to_velo:
    <out>/training/label_02/SSSS.txt          one row per labelled object and frame (17 columns)

Sequences are numbered 0000, 0001, ...; frames 000000, 000001, ... (10 Hz like raw).

Labels (read back by :func:`kitti_prep.io.tracking.read_tracking_labels`), one row per object and
frame in which at least one pixel of it is visible in image_02:

* type: COCO car -> ``Car``, truck -> ``Truck``, bus -> ``Truck`` (KITTI has no bus class; a
  10-12 m bus is a large rigid vehicle like KITTI's trucks, not a ``Van``), person ->
  ``Pedestrian``. No ``DontCare`` rows (every object is labelled).
* track id: the synthetic object id (the value of :meth:`SequenceGT.object_ids`).
* bbox: the extent of the object's **visible** pixels in image_02 (as KITTI's boxes are), as
  pixel centres ``(min u, min v, max u, max v)``, the convention of
  :func:`kitti_prep.evaluate.boxes.mask_bbox`.
* dimensions h w l, location, rotation_y: the tight box of the object's parts in its own frame
  (x forward = length, y left = width, z up = height), at this frame's time (persons: with the
  limbs' current poses). The synthetic cars have no wheels: their box starts 0.28 m above the
  ground where the body does, so the box projects onto the visible silhouette. ``location`` is
  the bottom-face centre in rectified cam 0 (``P2 @ [X; 1]`` projects it into image_02, which
  holds cam 2's 0.06 m offset); the gravity centre is exact. ``rotation_y`` is the heading
  (the object's x axis in cam 0) projected on the camera x-z plane: the object's small pitch
  and roll relative to the camera are dropped, as an upright KITTI box cannot hold them.
* alpha: ``rotation_y - atan2(x, z)`` of the gravity centre, wrapped to [-pi, pi).
* truncated: fraction of the projected box's (true pose, 8 corners) convex hull outside the
  image, in [0, 1]; 1 when a corner is behind the camera.
* occluded: from the visible fraction f = visible pixels / pixels of the unoccluded outline
  (clipped to the image): 0 if f >= 0.75, 1 if f >= 0.4, 2 otherwise; 3 (unknown) when the
  outline is not known (a part behind the camera).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from scipy import ndimage

from kitti_prep.geometry.se3 import invert
from kitti_prep.io.calib import write_calib_file
from kitti_prep.io.images import write_png
from kitti_prep.io._text import write_text_atomic
from kitti_prep.io.tracking import TrackingLabel, format_tracking_label
from kitti_prep.synth import rig as rg
from kitti_prep.synth.scene import World
from kitti_prep.synth.sequence import RenderedFrame
from kitti_prep.synth.write_odometry import OdometryWriter

TYPE_OF_CATEGORY = {3: "Car", 8: "Truck", 6: "Truck", 1: "Pedestrian"}
"""KITTI tracking type of each synthetic COCO category (bus -> Truck, see the module docstring)."""
OCCLUSION_LEVELS = (0.75, 0.4)
"""Visible fractions at or above which ``occluded`` is 0, then 1 (else 2)."""
NEAR = 0.1
_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], np.float64)


def tracking_calib_dict(rig: rg.Rig) -> dict[str, object]:
    """Contents of a tracking ``calib/SSSS.txt`` for the rig, keys with colons as in the
    official files: ``P0..P3`` (3x4), ``R0_rect`` (3x3), ``Tr_velo_to_cam`` (Velodyne to
    unrectified cam 0) and ``Tr_imu_to_velo`` (3x4), the values of the raw 2011_09_26 files."""
    d: dict[str, object] = {f"P{i}": rig.P(i) for i in range(4)}
    d["R0_rect"] = rg.R_RECT_00.copy()
    d["Tr_velo_to_cam"] = np.c_[rg.VELO_TO_CAM_R, rg.VELO_TO_CAM_T]
    d["Tr_imu_to_velo"] = np.c_[rg.IMU_TO_VELO_R, rg.IMU_TO_VELO_T]
    return d


def _wrap(a: float) -> float:
    return float((a + np.pi) % (2 * np.pi) - np.pi)


def _truncation(corners_cam2: np.ndarray, K: np.ndarray, size: tuple[int, int]) -> float:
    if (corners_cam2[:, 2] <= NEAR).any():
        return 1.0
    uv = corners_cam2[:, :2] / corners_cam2[:, 2:3] * np.array([K[0, 0], K[1, 1]]) + K[:2, 2]
    hull = cv2.convexHull(uv.astype(np.float32))
    full = float(cv2.contourArea(hull))
    if full <= 0:
        return 1.0
    h, w = size
    image = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]], np.float32)
    inside, _ = cv2.intersectConvexConvex(hull, image)
    return float(np.clip(1.0 - max(float(inside), 0.0) / full, 0.0, 1.0))


def frame_labels(world: World, rig: rg.Rig, frame: RenderedFrame,
                 part_object: np.ndarray | None = None) -> list[TrackingLabel]:
    """Label rows of one rendered frame (see the module docstring for every field).

    Args:
        world: the sequence's world (object geometry and classes).
        rig: the rig the frame was rendered with.
        frame: the rendered frame (part map, poses, outline areas of camera 2).
        part_object: ``world.part_object()`` (pass it to avoid recomputing), or None.

    Returns:
        Rows of the labelled objects (types in :data:`TYPE_OF_CATEGORY`), in object-id order.
    """
    table = world.part_object() if part_object is None else part_object
    ids = table[frame.part]
    slices = ndimage.find_objects(ids)
    T_world_cam0 = frame.T_world_cam2 @ rig.T_cam_cam0(2)
    T_cam0_world = invert(T_world_cam0)
    T_cam2_world = invert(frame.T_world_cam2)
    rows = []
    for i, obj in enumerate(world.objects):
        kind = TYPE_OF_CATEGORY.get(obj.category)
        if kind is None or obj.id > len(slices) or slices[obj.id - 1] is None:
            continue
        sv, su = slices[obj.id - 1]
        vv, uu = np.nonzero(ids[sv, su] == obj.id)
        visible = int(vv.size)
        # bbox of the visible pixels (pixel centres)
        bbox = (float(uu.min() + su.start), float(vv.min() + sv.start),
                float(uu.max() + su.start), float(vv.max() + sv.start))
        # tight box of the parts in the object frame
        parts = obj.T_obj_parts(frame.time)
        pts = np.concatenate([(_SIGNS * np.asarray(p.half, np.float64)) @ T[:3, :3].T + T[:3, 3]
                              for p, T in zip(obj.parts, parts)])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        l, w, h = hi - lo
        centre_obj = np.r_[(lo + hi) / 2.0, 1.0]
        T_world_obj = frame.T_world_obj[i]
        T_cam0_obj = T_cam0_world @ T_world_obj
        centre = (T_cam0_obj @ centre_obj)[:3]
        heading = T_cam0_obj[:3, 0]
        ry = float(np.arctan2(-heading[2], heading[0]))
        location = centre + np.array([0.0, h / 2.0, 0.0])
        alpha = _wrap(ry - np.arctan2(centre[0], centre[2]))
        box_obj = (lo + hi) / 2.0 + _SIGNS * (hi - lo) / 2.0
        T_cam2_obj = T_cam2_world @ T_world_obj
        corners = box_obj @ T_cam2_obj[:3, :3].T + T_cam2_obj[:3, 3]
        truncated = _truncation(corners, rig.K, rig.size)
        outline = frame.outline_area.get(obj.id, 0.0)
        if outline <= 0 or (corners[:, 2] <= NEAR).any():
            occluded = 3
        else:
            f = visible / outline
            occluded = 0 if f >= OCCLUSION_LEVELS[0] else 1 if f >= OCCLUSION_LEVELS[1] else 2
        rows.append(TrackingLabel(frame=frame.index, track_id=obj.id, type=kind,
                                  truncated=truncated, occluded=occluded, alpha=alpha,
                                  bbox=np.array(bbox), dimensions=np.array([h, w, l], np.float64),
                                  location=np.asarray(location, np.float64), rotation_y=ry))
    return rows


class TrackingWriter:
    """Writes the tracking training layout; sequences numbered 0000, 0001, ..."""

    split = "tracking"
    cams = (2, 3)

    def __init__(self, out: Path, rig: rg.Rig, n_sequences: int):
        self.out = Path(out)
        self.rig = rig
        self.base = self.out / "training"
        self.names = [f"{k:04d}" for k in range(n_sequences)]

    # numbered sequences on the same 10 Hz clock as the odometry layout
    sequence_names = OdometryWriter.sequence_names
    frame_indices = OdometryWriter.frame_indices
    times = OdometryWriter.times

    def left_images(self, k: int, index: int) -> list[str]:
        return [f"training/image_02/{self.names[k]}/{index:06d}.png"]

    def write_static(self) -> None:
        pass

    def begin_sequence(self, k: int, world: World, times: np.ndarray) -> dict:
        name = self.names[k]
        write_calib_file(self.base / "calib" / f"{name}.txt", tracking_calib_dict(self.rig))
        return {"name": name, "world": world, "part_object": world.part_object(), "rows": []}

    def timestamp_ns(self, ctx: dict, t: float) -> int:
        return -1  # the tracking benchmark publishes no timestamps

    def write_frame(self, ctx: dict, frame: RenderedFrame) -> None:
        name = ctx["name"]
        for c in self.cams:
            write_png(self.base / f"image_{c:02d}" / name / f"{frame.index:06d}.png", frame.images[c])
        ctx["rows"] += frame_labels(ctx["world"], self.rig, frame, ctx["part_object"])

    def end_sequence(self, ctx: dict, gt) -> None:
        text = "".join(format_tracking_label(row) + "\n" for row in ctx["rows"])
        write_text_atomic(self.base / "label_02" / f"{ctx['name']}.txt", text)
