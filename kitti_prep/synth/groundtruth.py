"""Exact ground truth of a synthetic sequence: storage in ``<out>/synth_gt/`` and accessors.

Layout (one folder per split and sequence; the sequence id is the reader's
:attr:`~kitti_prep.sample.SequenceSpec.sequence`, e.g. ``2011_09_26_drive_0001_sync``, ``00`` or
``000000``)::

    <out>/synth_gt/README.md
    <out>/synth_gt/<split>/detections.json       which GT object each noisy detection came from
    <out>/synth_gt/<split>/<sequence>/meta.json   rig, frames, objects (id, class, parts), files
    <out>/synth_gt/<split>/<sequence>/poses.npz   per frame: time, T_world_cam2, T_world_imu,
                                                  T_world_obj (F, N, 4, 4), T_world_part (F, P+1, 4, 4)
    <out>/synth_gt/<split>/<sequence>/frames/NNNNNN.npz
                                                  depth_planes (4, H, W) uint8: depth (H, W) float32
                                                  metres of camera 2 (inf = sky) as little-endian byte
                                                  planes (compresses 2x better; see gt_store);
                                                  part (H, W) uint16 global part id (0 = static world)

Frames are numbered as in the official file names (raw/odometry 0..N-1, flow2015 multiview 0..20).
All derived quantities (disparity, flow, scene flow, object motion) are computed here from depth,
part ids and poses, so they are exact up to float32 rounding of the depth.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kitti_prep.errors import ConfigError, DataLayoutError
from kitti_prep.geometry.se3 import invert

GT_DIR = "synth_gt"
NEAR = 0.1


def depth_to_planes(depth: np.ndarray) -> np.ndarray:
    """Byte planes of a float32 depth map, (4, H, W) uint8, little-endian byte k in plane k.

    Deflate compresses the planes twice as well and twice as fast as the float array (the sign
    and exponent bytes are almost constant). Inverse: :func:`planes_to_depth`.
    """
    d = np.ascontiguousarray(depth, dtype="<f4")
    return np.ascontiguousarray(np.moveaxis(d.view(np.uint8).reshape(d.shape + (4,)), -1, 0))


def planes_to_depth(planes: np.ndarray) -> np.ndarray:
    """float32 (H, W) depth from the (4, H, W) uint8 byte planes of :func:`depth_to_planes`."""
    return np.ascontiguousarray(np.moveaxis(planes, 0, -1)).view("<f4")[..., 0]


@dataclass(frozen=True)
class ObjectInfo:
    """One object of a sequence.

    Attributes:
        id: object id >= 1 (the value in :meth:`SequenceGT.object_ids`), the same in every frame.
        category: COCO id (car 3, bus 6, truck 8, person 1).
        name: class name.
        behaviour: ``parked``, ``ahead``, ``overtaking``, ``oncoming``, ``crossing``,
            ``pulling_out`` or ``walking``.
        rigid: False for persons (their limbs move relative to the body).
        parts: global part ids of the object's boxes.
    """

    id: int
    category: int
    name: str
    behaviour: str
    rigid: bool
    parts: tuple[int, ...]


class SequenceGT:
    """Accessors for the exact ground truth of one synthetic sequence (read-only, lazy).

    Frames are the official frame numbers (``frames`` lists them). Camera poses are
    ``T_world_cam`` of rectified camera ``cam`` (default 2, the left colour camera); the world is
    East-North-Up, ground at z = 0 (for ``raw`` the oxts world of pykitti is this world shifted by
    the first IMU position). Depth, part and object maps belong to camera 2.
    """

    def __init__(self, folder: str | os.PathLike):
        self.folder = Path(folder)
        meta_path = self.folder / "meta.json"
        if not meta_path.is_file():
            raise DataLayoutError(f"synthetic ground truth {meta_path} does not exist; run kitti-prep synth first")
        self.meta = json.loads(meta_path.read_text())
        with np.load(self.folder / "poses.npz") as z:
            self._poses = {k: z[k] for k in z.files}
        self.frames: tuple[int, ...] = tuple(int(i) for i in self.meta["frames"])
        self._row = {f: i for i, f in enumerate(self.frames)}
        self.K = np.array(self.meta["K"], dtype=np.float64)
        self.size = tuple(self.meta["size"])
        self.baseline = float(self.meta["baseline"])
        self.cam_tx = tuple(float(v) for v in self.meta["cam_tx"])
        self.objects = [ObjectInfo(o["id"], o["category"], o["name"], o["behaviour"], o["rigid"],
                                   tuple(o["parts"])) for o in self.meta["objects"]]
        self.part_object = np.array(self.meta["part_object"], np.int32)
        self._by_id = {o.id: i for i, o in enumerate(self.objects)}
        self._cache: dict[int, dict[str, np.ndarray]] = {}

    # -------------------------------------------------------------- stored quantities
    def _r(self, frame: int) -> int:
        if frame not in self._row:
            raise ConfigError(f"frame {frame} is not in {self.folder} (frames {self.frames[0]}..{self.frames[-1]})")
        return self._row[frame]

    def _load(self, frame: int) -> dict[str, np.ndarray]:
        self._r(frame)
        if frame not in self._cache:
            if len(self._cache) > 8:
                self._cache.clear()
            with np.load(self.folder / "frames" / f"{frame:06d}.npz") as z:
                planes = z["depth_planes"]
                self._cache[frame] = {
                    "depth": planes_to_depth(planes),
                    "part": z["part"],
                }
        return self._cache[frame]

    def time(self, frame: int) -> float:
        """Capture time of ``frame`` in seconds (sequence clock)."""
        return float(self._poses["times"][self._r(frame)])

    def timestamp_ns(self, frame: int) -> int:
        """Timestamp written to the official files, nanoseconds (raw/odometry), else -1."""
        return int(self._poses["timestamps_ns"][self._r(frame)])

    def depth(self, frame: int) -> np.ndarray:
        """Depth (camera z) of camera 2, (H, W) float32 metres; ``inf`` where the sky is."""
        return self._load(frame)["depth"]

    def part_ids(self, frame: int) -> np.ndarray:
        """Global part id per pixel of camera 2, (H, W) uint16; 0 = static world or sky."""
        return self._load(frame)["part"]

    def object_ids(self, frame: int) -> np.ndarray:
        """Object id per pixel of camera 2, (H, W) int32; 0 = static world or sky. The same
        object has the same id in every frame (see :attr:`objects`)."""
        return self.part_object[self.part_ids(frame)]

    def sky(self, frame: int) -> np.ndarray:
        """True where camera 2 sees the sky (no ground truth there), (H, W) bool."""
        return ~np.isfinite(self.depth(frame))

    def T_world_cam(self, frame: int, cam: int = 2) -> np.ndarray:
        """Pose of rectified camera ``cam`` (0..3) at ``frame``, (4, 4) float64."""
        T = self._poses["T_world_cam2"][self._r(frame)]
        T_cam2_cam = np.eye(4)
        T_cam2_cam[0, 3] = self.cam_tx[2] - self.cam_tx[cam]
        return T @ T_cam2_cam

    def T_world_imu(self, frame: int) -> np.ndarray:
        """Pose of the IMU (x forward, y left, z up) at ``frame``, (4, 4) float64."""
        return self._poses["T_world_imu"][self._r(frame)]

    def T_world_obj(self, frame: int, obj_id: int) -> np.ndarray:
        """Pose of object ``obj_id`` at ``frame`` (object x forward, y left, z up; origin on the
        ground below its centre), (4, 4) float64."""
        if obj_id not in self._by_id:
            raise ConfigError(f"no object {obj_id} in {self.folder}")
        return self._poses["T_world_obj"][self._r(frame), self._by_id[obj_id]]

    def T_world_part(self, frame: int) -> np.ndarray:
        """World pose of every part at ``frame``, (P + 1, 4, 4); entry 0 is the identity."""
        return self._poses["T_world_part"][self._r(frame)]

    def object(self, obj_id: int) -> ObjectInfo:
        """The :class:`ObjectInfo` of ``obj_id``."""
        if obj_id not in self._by_id:
            raise ConfigError(f"no object {obj_id} in {self.folder}")
        return self.objects[self._by_id[obj_id]]

    # -------------------------------------------------------------- derived quantities
    def disparity(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        """Left disparity ``fx * baseline / depth`` of camera 2 (pixels) and its valid mask
        (not sky), both (H, W); float32 / bool."""
        d = self.depth(frame)
        valid = np.isfinite(d)
        disp = np.zeros(d.shape, np.float32)
        disp[valid] = (self.K[0, 0] * self.baseline / d[valid].astype(np.float64)).astype(np.float32)
        return disp, valid

    def T_src_tgt(self, tgt: int, src: int, cam: int = 2) -> np.ndarray:
        """Ego-motion: maps points of camera ``cam`` at ``tgt`` to camera ``cam`` at ``src``,
        (4, 4) (docs/conventions.md: ``T_src_tgt`` of a triplet with tgt = t, src = t +- 1)."""
        return invert(self.T_world_cam(src, cam)) @ self.T_world_cam(tgt, cam)

    def T_obj(self, obj_id: int, frame: int, to: int, cam: int = 2) -> np.ndarray:
        """The object's own rigid motion from ``frame`` to ``to`` in camera-``frame``
        coordinates, (4, 4): maps a point of the object at ``frame`` (camera ``frame``
        coordinates) to where that point is at ``to`` (still camera ``frame`` coordinates).
        Identity for static objects. For persons it is the motion of the body (torso box's
        object frame), not of the limbs."""
        T_c = self.T_world_cam(frame, cam)
        return invert(T_c) @ self.T_world_obj(to, obj_id) @ invert(self.T_world_obj(frame, obj_id)) @ T_c

    def pseudo_motion(self, obj_id: int, frame: int, to: int, cam: int = 2) -> np.ndarray:
        """The paper's pseudo object motion ``T_{t->s} @ T_obj``: maps points of the object in
        camera ``frame`` to camera ``to``, (4, 4) (what ObjMotion-net predicts)."""
        return self.T_src_tgt(frame, to, cam) @ self.T_obj(obj_id, frame, to, cam)

    def points(self, frame: int) -> np.ndarray:
        """3D points of camera 2 at ``frame`` (camera frame), (H, W, 3) float64 (inf at sky)."""
        d = self.depth(frame).astype(np.float64)
        h, w = d.shape
        u = (np.arange(w) - self.K[0, 2]) / self.K[0, 0]
        v = (np.arange(h) - self.K[1, 2]) / self.K[1, 1]
        return np.stack([u[None, :] * d, v[:, None] * d, d], -1)

    def moved_points(self, frame: int, to: int) -> tuple[np.ndarray, np.ndarray]:
        """Where each pixel's 3D point of ``frame`` is at time ``to``, in camera-2-at-``to``
        coordinates, (H, W, 3) float64, and the valid mask (not sky), (H, W) bool. Static
        points move with the camera only; object points move with their part."""
        X = self.points(frame)
        valid = np.isfinite(X[..., 2])
        parts = self.part_ids(frame)
        P0 = self.T_world_part(frame)
        P1 = self.T_world_part(to)
        M = P1 @ invert(P0)  # per part: world point at frame -> world point at to
        M[0] = np.eye(4)
        T = invert(self.T_world_cam(to)) @ M @ self.T_world_cam(frame)  # (P+1, 4, 4)
        out = np.zeros_like(X)
        Xv = X[valid]
        Tv = T[parts[valid]]
        out[valid] = np.einsum("nij,nj->ni", Tv[:, :3, :3], Xv) + Tv[:, :3, 3]
        return out, valid

    def scene_flow(self, frame: int, to: int) -> tuple[np.ndarray, np.ndarray]:
        """3D motion of each pixel's point from ``frame`` to ``to`` in camera-2-at-``frame``
        coordinates (metres), (H, W, 3) float64, and the valid mask."""
        Y, valid = self.moved_points(frame, to)
        T = invert(self.T_world_cam(frame)) @ self.T_world_cam(to)
        Yf = Y @ T[:3, :3].T + T[:3, 3]
        X = self.points(frame)
        sf = np.where(valid[..., None], Yf - np.where(valid[..., None], X, 0), 0.0)
        return sf, valid

    def flow(self, frame: int, to: int) -> tuple[np.ndarray, np.ndarray]:
        """Optical flow of camera 2 from ``frame`` to ``to``, (H, W, 2) float32 ``(du, dv)``
        pixels, and valid mask (not sky, point in front of the camera at ``to``; targets
        outside the image are kept, as in KITTI's ``flow_occ``)."""
        Y, valid = self.moved_points(frame, to)
        valid &= Y[..., 2] > NEAR
        z = np.where(valid, Y[..., 2], 1.0)
        u = self.K[0, 0] * Y[..., 0] / z + self.K[0, 2]
        v = self.K[1, 1] * Y[..., 1] / z + self.K[1, 2]
        h, w = valid.shape
        flow = np.stack([u - np.arange(w)[None, :], v - np.arange(h)[:, None]], -1)
        flow[~valid] = 0
        return flow.astype(np.float32), valid

    def disparity_at(self, frame: int, to: int) -> tuple[np.ndarray, np.ndarray]:
        """Disparity at time ``to`` of each pixel's point of ``frame`` (KITTI ``disp_occ_1``
        for to = frame + 1), (H, W) float32, and valid mask."""
        Y, valid = self.moved_points(frame, to)
        valid &= Y[..., 2] > NEAR
        disp = np.zeros(valid.shape, np.float32)
        disp[valid] = (self.K[0, 0] * self.baseline / Y[..., 2][valid]).astype(np.float32)
        return disp, valid

    def visible_at(self, frame: int, to: int, rel_tol: float = 0.01) -> np.ndarray:
        """True where the pixel's point of ``frame`` is visible in camera 2 at ``to`` (inside
        the image and not occluded: depth at its target pixel within ``rel_tol``), (H, W)."""
        Y, valid = self.moved_points(frame, to)
        valid &= Y[..., 2] > NEAR
        z = np.where(valid, Y[..., 2], 1.0)
        u = np.round(self.K[0, 0] * Y[..., 0] / z + self.K[0, 2])
        v = np.round(self.K[1, 1] * Y[..., 1] / z + self.K[1, 2])
        h, w = valid.shape
        inside = valid & (u >= 0) & (u < w) & (v >= 0) & (v < h)
        d_to = self.depth(to)
        ui = np.clip(u, 0, w - 1).astype(np.int64)
        vi = np.clip(v, 0, h - 1).astype(np.int64)
        dt = d_to[vi, ui].astype(np.float64)
        return inside & (np.abs(dt - z) <= rel_tol * z + 0.05)

    def moving_objects(self, frame: int, to: int, tol: float = 1e-4) -> list[int]:
        """Ids of the objects whose pose changes between ``frame`` and ``to``."""
        out = []
        for o in self.objects:
            d = self.T_world_obj(to, o.id) - self.T_world_obj(frame, o.id)
            if np.abs(d).max() > tol:
                out.append(o.id)
        return out


def gt_folder(out: str | os.PathLike, split: str, sequence: str) -> Path:
    """Folder of a sequence's ground truth: ``<out>/synth_gt/<split>/<sequence>``."""
    return Path(out) / GT_DIR / split / _sequence_name(split, sequence)


def _sequence_name(split: str, sequence) -> str:
    seq = str(sequence)
    if split.startswith("flow2015"):
        seq = seq[len("training_"):] if seq.startswith("training_") else seq
        if seq.startswith("testing_") and seq[8:].isdigit():
            return f"testing_{int(seq[8:]):06d}"
        return f"{int(seq):06d}" if seq.isdigit() else seq
    if split == "odometry" and seq.isdigit():
        return f"{int(seq):02d}"
    return seq


def load_ground_truth(out: str | os.PathLike, split: str, sequence) -> SequenceGT:
    """Open the ground truth of one synthetic sequence.

    Args:
        out: the folder given to :func:`kitti_prep.synth.generate` (the split root).
        split: ``"raw"``, ``"flow2015"`` (also for ``flow2015_multiview``) or ``"odometry"``.
        sequence: the sequence id as the readers name it (``2011_09_26_drive_0001_sync``,
            ``000003`` or ``training_000003``, ``testing_000000``, ``00``); ints are accepted for
            flow2015 training scenes and odometry.

    Returns:
        A :class:`SequenceGT`.

    Raises:
        DataLayoutError: no ground truth for that split/sequence under ``out``.
    """
    split = "flow2015" if split == "flow2015_multiview" else split
    folder = gt_folder(out, split, sequence)
    if not folder.is_dir():
        have = sorted(p.name for p in folder.parent.iterdir()) if folder.parent.is_dir() else []
        raise DataLayoutError(
            f"no synthetic ground truth at {folder} (have: {', '.join(have) or 'none'}); "
            f"generate it with kitti-prep synth --split {split} --out {out}")
    return SequenceGT(folder)


def list_sequences(out: str | os.PathLike, split: str) -> list[str]:
    """Sequence ids with ground truth under ``out`` for ``split``, sorted."""
    split = "flow2015" if split == "flow2015_multiview" else split
    base = Path(out) / GT_DIR / split
    return sorted(p.name for p in base.iterdir() if (p / "meta.json").is_file()) if base.is_dir() else []
