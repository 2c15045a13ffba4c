"""A kitti-prep build as a drop-in for monodepth2's ``KITTIRAWDataset`` (torch).

In a nianticlabs/monodepth2 checkout, ``trainer.py`` picks its dataset class from
``datasets_dict``; one more entry, ``"kitti_prep": KittiPrepMonoDataset``, makes ``--dataset
kitti_prep --data_path BUILD --split NAME`` train on a build whose split files
``kitti-prep export --format monodepth2`` wrote to ``splits/NAME`` (README, "Using the shards
with other trainers").

A split line names one triplet and the camera of its target frame, as monodepth2's own lines do::

    <sequence> <frame index> <l|r>        e.g. "2011_09_26_drive_0001_sync 17 l"

``dataset[i]`` is monodepth2's sample dict, every value a tensor:

    ("color", f, s), ("color_aug", f, s)   (3, h_s, w_s) float32 in [0, 1], RGB, for f in
                                           frame_idxs (0, -1, 1 and "s" = the stereo partner
                                           of frame 0) and s in range(num_scales), with
                                           h_s, w_s = height // 2**s, width // 2**s
    ("K", s), ("inv_K", s)                 (4, 4) float32, intrinsics of the scale-s image in px
    "stereo_T"                             (4, 4) float32, target camera -> partner camera
                                           (only with "s" in frame_idxs), translation in metres
    "depth_gt"                             (1, 375, 1242) float32 metres, 0 = unknown (only for
                                           builds with a depth_gt stage or disparity ground
                                           truth)
    # extras, under names monodepth2 never reads:
    "kp_T_src_tgt"                         (2, 4, 4) float32, pre-computed ego-motion of the
                                           target camera, t -> t-1 and t -> t+1 (flip applied)
    "kp_vo_ok"                             (2,) bool, whether that ego-motion can be trusted
    "kp_instances"                         (3, height, width) uint8, aligned instance maps of
                                           t-1, t, t+1 (0 = background; all 0 for "r" lines)

In a DataLoader worker a batch's tensors are written, images already float32 ``x / 255``, into
shared memory that the worker reuses, laid out as the collated batch
(:mod:`kitti_prep.train.transport`); the main process receives views of it, with nothing to
copy or convert, so a trainer receives, with or without workers, what torch's default collate
of the float32 samples gives (keys, shapes, dtypes and values). monodepth2's ``trainer.py``
runs unmodified.

Augmentation as in monodepth2 (``is_train`` only): colour jitter with probability 1/2 (the same
draw for every frame and scale, see :mod:`kitti_prep.adapters.color_jitter`) and a horizontal
flip with probability 1/2 that also flips the sign of the stereo baseline.

Where this differs from monodepth2 on purpose:

- ``K``: monodepth2's KITTI loader uses one normalised K for every drive (``cx = 0.5 * w``,
  ``fx = 0.58 * w``) and scales it by ``w_s``, ``h_s``. Here ``K`` is the build's own K of the
  image, rescaled to each scale by the project's pixel-centre rule (``cx_s = (cx + 0.5) w_s / W
  - 0.5``, :func:`kitti_prep.geometry.scale_intrinsics`), and mirrored with the image on a flip
  (``cx -> w_s - 1 - cx``). monodepth2's warping samples pixel centres at integer coordinates,
  so this is the K that makes its warping exact.
- ``stereo_T`` uses the build's baseline in metres, not monodepth2's fixed 0.1, so stereo-trained
  depths come out in metres (evaluate without monodepth2's 5.4 stereo scale factor).
- The pyramid is built with OpenCV's area filter (a 2x2 box for each halving), not PIL's Lanczos.
- ``depth_gt`` from a build's ``gt/depth_gt`` (stage ``depth_gt``,
  :mod:`kitti_prep.stages.depth_gt`) is what monodepth2's ``KITTIRAWDataset.get_depth`` makes: the
  velodyne scan projected with
  ``generate_depth_map`` (at 1/256 m steps: it is stored as uint16 x 256), then
  ``skimage.transform.resize(depth, (375, 1242), order=0, preserve_range=True,
  mode='constant')``. The stage stores camera 2 only, so an ``r`` line gets zeros where
  monodepth2 would project into camera 3.
"""

from __future__ import annotations

import os
import random
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset, get_worker_info

from kitti_prep.adapters.color_jitter import Jitter
from kitti_prep.errors import ConfigError
from kitti_prep.geometry import scale_intrinsics
from kitti_prep.train.transport import ship, ship_batch

FULL_RES_SHAPE = (375, 1242)
"""(height, width) of ``depth_gt``: monodepth2 evaluates every KITTI frame at this size."""
SIDES = ("l", "r")
_MIRROR = np.diag([-1.0, 1.0, 1.0, 1.0])


def parse_line(line: str, source: str = "split file") -> tuple[str, int, str]:
    """Split a monodepth2 split line into ``(sequence, frame index, side)``.

    Raises:
        ConfigError: the line is not ``<sequence> <frame index> <l|r>``.
    """
    parts = line.split()
    if len(parts) != 3 or not parts[1].lstrip("-").isdigit() or parts[2] not in SIDES:
        raise ConfigError(f"{source}: line {line.strip()!r} is not '<sequence> <frame index> <l|r>' "
                          "(write the files with kitti-prep export --format monodepth2)")
    return parts[0], int(parts[1]), parts[2]


def line_of(key: str, side: str) -> str:
    """The split line of triplet ``key`` (``"<sequence>/<frame:010d>"``) seen from ``side``."""
    sequence, frame = key.rsplit("/", 1)
    return f"{sequence} {int(frame)} {side}"


class KittiPrepMonoDataset(Dataset):
    """monodepth2's ``MonoDataset`` interface over a kitti-prep build (module docstring).

    Args:
        data_path: a kitti-prep build folder (``manifest.json`` and shards).
        filenames: split lines ``"<sequence> <frame index> <l|r>"`` naming the build's triplets.
        height, width: size of the scale-0 images in px (the build's size unless resized here).
        frame_idxs: frames to load: a subset of ``0, -1, 1`` and ``"s"``.
        num_scales: pyramid levels (monodepth2 passes 4).
        is_train: enable the colour jitter and flip.
        img_ext: accepted for monodepth2's signature; the images come from the shards.

    Raises:
        ShardError: ``data_path`` is not a readable build.
        ConfigError: a bad line, a triplet the build lacks, or an unsupported frame index.
    """

    def __init__(self, data_path, filenames, height, width, frame_idxs, num_scales,
                 is_train=False, img_ext=".jpg"):
        from kitti_prep.shards import ShardDataset

        super().__init__()
        bad = [f for f in frame_idxs if f not in (0, -1, 1, "s")]
        if bad:
            raise ConfigError(f"frame_idxs {bad} not in a kitti-prep build: it holds t-1, t, t+1 "
                              "and the stereo partner (0, -1, 1, 's')")
        if num_scales < 1 or height < 2 ** (num_scales - 1) or width < 2 ** (num_scales - 1):
            raise ConfigError(f"{num_scales} scales do not fit a {height}x{width} image")
        self.data_path = Path(data_path)
        self.filenames = list(filenames)
        self.height, self.width = int(height), int(width)
        self.frame_idxs = list(frame_idxs)
        self.num_scales = int(num_scales)
        self.is_train = bool(is_train)
        self.img_ext = img_ext
        self._shards = ShardDataset(self.data_path)
        self._items = self._resolve(self.filenames)

    def _resolve(self, lines) -> list[tuple[int, str]]:
        items = []
        for line in lines:
            sequence, frame, side = parse_line(line, f"split for {self.data_path}")
            key = f"{sequence}/{frame:010d}"
            try:
                items.append((self._shards.index_of(key), side))
            except KeyError:
                raise ConfigError(f"split line {line.strip()!r}: build {self.data_path} has no "
                                  f"triplet {key} (export the split from this build)") from None
        return items

    def __len__(self) -> int:
        return len(self._items)

    def __getitem__(self, index: int) -> dict:
        inputs = self._sample(index)
        if get_worker_info() is None:
            return to_float(inputs)
        return ship(self, inputs, list(inputs), to_float=[k for k in inputs if _is_image(k)])

    def __getitems__(self, indices) -> list[dict]:
        """The samples of one batch (the DataLoader calls this with a batch's indices); from a
        worker they travel together, as their collated batch (module docstring)."""
        samples = [self._sample(index) for index in indices]
        if get_worker_info() is None or not samples:
            return [to_float(inputs) for inputs in samples]
        return ship_batch(self, samples, list(samples[0]),
                          to_float=[k for k in samples[0] if _is_image(k)])

    def _sample(self, index: int) -> dict:
        """The sample dict with its images still (3, h_s, w_s) uint8."""
        do_color_aug = self.is_train and random.random() > 0.5
        do_flip = self.is_train and random.random() > 0.5
        row, side = self._items[index]
        sample = self._shards[row]
        own, other = (sample["left"], sample["right"]) if side == "l" else (sample["right"], sample["left"])
        src_hw = own.shape[1:3]
        images = {f: (other[1] if f == "s" else own[f + 1]) for f in self.frame_idxs}
        jitter = Jitter.draw(np.random.default_rng(random.getrandbits(64))) if do_color_aug else None

        inputs: dict = {}
        for f, image in images.items():
            level = self._resize(image, (self.height, self.width))
            for s in range(self.num_scales):
                if s:
                    level = cv2.resize(level, (self.width // 2 ** s, self.height // 2 ** s),
                                       interpolation=cv2.INTER_AREA)
                if do_flip:
                    level_f = cv2.flip(level, 1)
                else:
                    level_f = level
                color = _chw(level_f)
                inputs[("color", f, s)] = color
                inputs[("color_aug", f, s)] = _chw(jitter(level_f)) if jitter else color

        K_full = scale_intrinsics(sample["K"], src_hw, (self.height, self.width))
        for s in range(self.num_scales):
            hw = (self.height // 2 ** s, self.width // 2 ** s)
            K = np.eye(4)
            K[:3, :3] = scale_intrinsics(K_full, (self.height, self.width), hw)
            if do_flip:
                K[0, 2] = hw[1] - 1 - K[0, 2]
            inputs[("K", s)] = torch.from_numpy(K.astype(np.float32))
            inputs[("inv_K", s)] = torch.from_numpy(np.linalg.inv(K).astype(np.float32))

        baseline = float(sample["baseline"])
        if "s" in self.frame_idxs:
            stereo_T = np.eye(4, dtype=np.float32)
            stereo_T[0, 3] = (-1 if side == "l" else 1) * (-1 if do_flip else 1) * baseline
            inputs["stereo_T"] = torch.from_numpy(stereo_T)
        depth = _depth_gt(sample, side, do_flip)
        if depth is not None:
            inputs["depth_gt"] = torch.from_numpy(depth[None])
        inputs.update(self._extras(sample, side, do_flip, baseline))
        return inputs

    def _resize(self, image: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
        if image.shape[:2] == hw:
            return image
        shrink = hw[0] * hw[1] < image.shape[0] * image.shape[1]
        return cv2.resize(image, (hw[1], hw[0]),
                          interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)

    def _extras(self, sample: dict, side: str, do_flip: bool, baseline: float) -> dict:
        T = sample["T_src_tgt"].astype(np.float64)
        if side == "r":  # the same motion seen from the right camera: C T C^-1
            C = np.eye(4)
            C[0, 3] = -baseline
            T = C @ T @ np.linalg.inv(C)
        if do_flip:
            T = _MIRROR @ T @ _MIRROR
        if side == "l":
            labels = sample["instances"]
            if labels.shape[1:] != (self.height, self.width):
                labels = np.stack([cv2.resize(m, (self.width, self.height),
                                              interpolation=cv2.INTER_NEAREST) for m in labels])
            if do_flip:
                labels = np.ascontiguousarray(labels[:, :, ::-1])
        else:
            labels = np.zeros((3, self.height, self.width), np.uint8)
        return {"kp_T_src_tgt": torch.from_numpy(T.astype(np.float32)),
                "kp_vo_ok": torch.from_numpy(sample["vo_ok"].astype(bool)),
                "kp_instances": torch.from_numpy(labels)}


def _chw(image: np.ndarray) -> torch.Tensor:
    """(H, W, 3) uint8 -> (3, H, W) uint8, contiguous: collating contiguous planes is a plain
    copy (a strided permute copy costs several times more)."""
    planes = np.empty((3,) + image.shape[:2], np.uint8)
    cv2.split(image, [planes[0], planes[1], planes[2]])
    return torch.from_numpy(planes)


def _is_image(key) -> bool:
    return isinstance(key, tuple) and key[0] in ("color", "color_aug")


def to_float(inputs: dict) -> dict:
    """monodepth2's images from uint8: every ``("color"|"color_aug", f, s)`` value becomes
    float32 in [0, 1] (``x / 255``, as torchvision's ``ToTensor``); other values are kept.

    Args:
        inputs: a sample dict (images (3, h, w)) or a collated batch (images (B, 3, h, w)) whose
            images are uint8 RGB.

    Returns:
        A new plain dict with the same keys; an image shared by two keys (``color_aug`` without
        jitter) is converted once and shared again.
    """
    done: dict[int, torch.Tensor] = {}
    out = {}
    for key, value in inputs.items():
        if _is_image(key) and value.dtype == torch.uint8:
            if id(value) not in done:
                done[id(value)] = value.float().div_(255.0)
            value = done[id(value)]
        out[key] = value
    return out


def _depth_gt(sample: dict, side: str, do_flip: bool) -> np.ndarray | None:
    """Depth in metres at :data:`FULL_RES_SHAPE` from the build's ``depth_gt`` or, without it,
    its disparity GT (0 = unknown).

    Both belong to the left camera of frame t: an ``r`` line gets zeros, so that every item of a
    batch carries the key.
    """
    gt = sample.get("gt")
    if not gt or not ("depth_gt" in gt or "disp_occ_0" in gt):
        return None
    if side == "r":
        return np.zeros(FULL_RES_SHAPE, np.float32)
    if "depth_gt" in gt:
        import skimage.transform

        depth = gt["depth_gt"].astype(np.float32) / np.float32(256)
        depth = skimage.transform.resize(depth, FULL_RES_SHAPE, order=0, preserve_range=True,
                                         mode="constant").astype(np.float32)
        return np.ascontiguousarray(depth[:, ::-1]) if do_flip else depth
    disp = gt["disp_occ_0"].astype(np.float64)
    valid = gt.get("disp_occ_0_valid", disp > 0) & (disp > 0)
    fx = float(sample["K_native"][0, 0])
    depth = np.where(valid, fx * float(sample["baseline"]) / np.where(valid, disp, 1.0), 0.0)
    depth = cv2.resize(depth.astype(np.float32), FULL_RES_SHAPE[::-1], interpolation=cv2.INTER_NEAREST)
    return np.ascontiguousarray(depth[:, ::-1]) if do_flip else depth


def read_split(path: str | os.PathLike) -> list[str]:
    """The non-empty lines of a monodepth2 split file (as monodepth2's ``readlines``)."""
    from kitti_prep.errors import DataLayoutError

    path = Path(path)
    if not path.is_file():
        raise DataLayoutError(f"split file {path} does not exist (kitti-prep export --format monodepth2)")
    return [line for line in path.read_text().splitlines() if line.strip()]
