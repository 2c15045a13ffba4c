"""Torch Dataset over a shard folder, with geometry-preserving flips and colour augmentation.

:class:`TripletDataset` wraps :class:`kitti_prep.shards.ShardDataset`, which opens each HDF5 file
lazily and again in every DataLoader worker (handles are dropped on pickling and on fork). A
sample is a dict of tensors (images stay ``uint8`` and channels-last so that workers only copy
bytes; :func:`to_float_images` makes ``(B, 3, 3, H, W)`` floats on the device; from a DataLoader
worker a batch's tensors travel together through reused shared memory,
:mod:`kitti_prep.train.transport`, and arrive as torch's default collate gives them)::

    key            str
    left, right    (3, H, W, 3)  uint8    frames t-1, t, t+1
    K              (3, 3)        float32  intrinsics of the (possibly cropped/flipped) left image
    baseline       ()            float32  metres; negative after a "mirror" flip
    width          ()            float32  width in pixels of the full (uncropped) image K
                                          belongs to: Depth-net's disparity unit
    T_src_tgt      (2, 4, 4)     float32  camera t -> t-1, camera t -> t+1 of the left camera
    vo_ok          (2,)          bool
    instances      (3, H, W)     uint8    label maps of the left frames (ids > max_instances -> 0)
    instance_class (M,)          int64    M = max_instances, 0 where unused
    color          (4,)          float32  brightness, contrast, saturation, hue shift
    flipped        ()            bool
    depth_frame    ()            int64    the frame (0, 1 or 2) the depth stage trains on

Flips (each with probability ``flip_prob``) keep the geometry exact:

- ``"swap"`` (monodepth-style): every image is flipped horizontally and left and right are
  swapped, so the new left camera is the mirrored old right camera. With ``S = diag(-1,1,1,1)``
  and ``C`` the translation by ``-baseline`` along x (old left -> old right camera), the new
  ego-motion is ``T' = S C T C^-1 S`` (equal to ``S T S`` for a pure translation) and
  ``cx' = W - 1 - cx``. The instance maps belong to the old left camera (now the right one), so a
  swapped sample carries no instances (all zero).
- ``"mirror"``: every image is flipped and left stays left; the right camera now sits at
  ``-baseline``, ``T' = S T S``, ``cx' = W - 1 - cx`` and the instance maps are flipped with the
  images, so instances survive.
- ``"none"``: no flip.

Colour augmentation parameters are drawn per sample (the same for all six images) and applied on
the device by :func:`color_augment`; the networks see augmented images, the losses the originals.
The depth stage needs only a stereo pair, so it trains on one frame of the triplet drawn per
sample (``depth_frame``): every frame of a build is a training image, not only the middle ones
(on short synthetic drives of 4 frames, twice as many distinct images).

A sample's crop, flip, colour and depth frame come from its own random generator, seeded by
``(seed, epoch, index)`` for a plain index (a DataLoader's default sampler; call
:meth:`TripletDataset.set_epoch` before each epoch, as with torch's ``DistributedSampler``) and by
``(seed, position)`` for the ``(index, position)`` items of :class:`StepSampler` (the bundled
loop), so every epoch gets fresh augmentation and the stream is reproducible whatever the number
of workers.
"""

from __future__ import annotations

import os

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset, Sampler, get_worker_info

from kitti_prep.errors import ConfigError, ShapeError
from kitti_prep.train.transport import ship, ship_batch

FLIPS = ("none", "swap", "mirror")
_S = np.diag([-1.0, 1.0, 1.0, 1.0])
_IDENTITY_COLOR = np.array([1.0, 1.0, 1.0, 0.0], np.float32)


def _translation_x(x: float) -> np.ndarray:
    C = np.eye(4)
    C[0, 3] = x
    return C


def _hflip(stack: np.ndarray) -> np.ndarray:
    """Mirror every image of a (N, H, W[, C]) stack along its width (cv2.flip: SIMD, ~10x
    faster than copying a reversed numpy view)."""
    stack = np.ascontiguousarray(stack)
    out = np.empty_like(stack)
    for j in range(len(stack)):
        cv2.flip(stack[j], 1, dst=out[j])
    return out


def flip_sample(sample: dict, mode: str) -> dict:
    """Flip one numpy sample dict horizontally, keeping its geometry exact.

    Args:
        sample: dict with ``left``/``right`` (3, H, W, 3), ``K`` (3, 3), ``baseline``,
            ``T_src_tgt`` (2, 4, 4), ``instances`` (3, H, W) and ``instance_class`` (M,).
        mode: ``"swap"`` or ``"mirror"`` (see the module docstring); ``"none"`` returns the
            sample unchanged.

    Returns:
        A new dict (arrays copied, contiguous).

    Raises:
        ConfigError: unknown ``mode``.
    """
    if mode not in FLIPS:
        raise ConfigError(f"unknown flip mode {mode!r}; valid: {', '.join(FLIPS)}")
    if mode == "none":
        return sample
    out = dict(sample)
    w = sample["left"].shape[2]
    left, right = _hflip(sample["left"]), _hflip(sample["right"])
    K = np.array(sample["K"], np.float64)
    K[0, 2] = (w - 1) - K[0, 2]
    K[0, 1] = -K[0, 1]
    T = np.asarray(sample["T_src_tgt"], np.float64)
    b = float(sample["baseline"])
    if mode == "swap":
        out["left"], out["right"] = right, left
        C = _translation_x(-b)
        M = _S @ C
        T = M @ T @ np.linalg.inv(M)
        out["instances"] = np.zeros_like(sample["instances"])
        out["instance_class"] = np.zeros_like(sample["instance_class"])
    else:
        out["left"], out["right"] = left, right
        out["baseline"] = np.float32(-b)
        T = _S @ T @ _S
        out["instances"] = _hflip(sample["instances"])
    out["K"] = K.astype(np.float32)
    out["T_src_tgt"] = T.astype(np.float32)
    return out


def crop_sample(sample: dict, top: int, left_col: int, size: tuple[int, int]) -> dict:
    """Crop every image and label map of a sample to ``size`` at ``(top, left_col)``; shift ``K``.

    Args:
        sample: numpy sample dict (see :func:`flip_sample`).
        top, left_col: row and column of the crop's first pixel.
        size: crop (height, width).

    Returns:
        A new dict with ``cx -= left_col`` and ``cy -= top``.

    Raises:
        ShapeError: the crop does not fit inside the images.
    """
    h, w = size
    H, W = sample["left"].shape[1:3]
    if top < 0 or left_col < 0 or top + h > H or left_col + w > W:
        raise ShapeError(f"crop {h}x{w} at ({top}, {left_col}) does not fit images {H}x{W}")
    out = dict(sample)
    rows, cols = slice(top, top + h), slice(left_col, left_col + w)
    out["left"] = np.ascontiguousarray(sample["left"][:, rows, cols])
    out["right"] = np.ascontiguousarray(sample["right"][:, rows, cols])
    out["instances"] = np.ascontiguousarray(sample["instances"][:, rows, cols])
    K = np.array(sample["K"], np.float32)
    K[0, 2] -= left_col
    K[1, 2] -= top
    out["K"] = K
    return out


class TripletDataset(Dataset):
    """Training triplets of a shard folder as torch tensors.

    Args:
        folder: a build's output folder (``manifest.json`` + shards).
        subset: None (all), ``"train"`` or ``"val"`` as the manifest assigns sequences.
        flip: ``"none"``, ``"swap"`` or ``"mirror"`` (module docstring).
        flip_prob: probability of flipping a sample.
        color_aug: draw colour augmentation parameters (else identity parameters).
        crop: optional (height, width) random crop (multiples of 32 for Depth-net).
        max_instances: instance slots per sample; instances with larger ids become background.
        seed: base seed of the per-sample randomness.

    Items: ``ds[index]`` draws the sample's crop, flip and colour from ``(seed, epoch, index)``
    (:meth:`set_epoch`; epoch 0 until set); ``ds[(index, position)]`` from ``(seed, position)``
    whatever the epoch (:class:`StepSampler`'s stream positions).

    Raises:
        ConfigError: bad option values. ShardError: unreadable folder (from ShardDataset).
    """

    def __init__(self, folder: str | os.PathLike, subset: str | None = None, *, flip: str = "none",
                 flip_prob: float = 0.5, color_aug: bool = True,
                 crop: tuple[int, int] | None = None, max_instances: int = 16, seed: int = 0):
        from kitti_prep.shards import ShardDataset

        if flip not in FLIPS:
            raise ConfigError(f"unknown flip mode {flip!r}; valid: {', '.join(FLIPS)}")
        if not 0.0 <= flip_prob <= 1.0:
            raise ConfigError(f"flip_prob must be in [0, 1], got {flip_prob}")
        if max_instances < 0:
            raise ConfigError(f"max_instances must be >= 0, got {max_instances}")
        self.shards = ShardDataset(folder, subset=subset)
        self.flip, self.flip_prob, self.color_aug = flip, float(flip_prob), bool(color_aug)
        self.crop = None if crop is None else (int(crop[0]), int(crop[1]))
        self.max_instances, self.seed = int(max_instances), int(seed)
        # shared memory: DataLoader workers, persistent ones included, see the epoch set later
        self._epoch = torch.zeros((), dtype=torch.int64).share_memory_()

    def __len__(self) -> int:
        return len(self.shards)

    @property
    def epoch(self) -> int:
        """The epoch that seeds plain-index items (:meth:`set_epoch`)."""
        return int(self._epoch)

    def set_epoch(self, epoch: int) -> None:
        """Seed the augmentation of plain-index items by ``(seed, epoch, index)`` from now on.

        Call it before iterating a DataLoader for each epoch (as torch's ``DistributedSampler``
        asks), so that a sample gets a new crop, flip and colour every epoch and the same ones
        again in a rerun. It reaches DataLoader workers, persistent ones included, for the next
        iteration. ``(index, position)`` items of :class:`StepSampler` do not depend on it.

        Args:
            epoch: epoch number, >= 0.

        Raises:
            ConfigError: a negative epoch.
        """
        if int(epoch) < 0:
            raise ConfigError(f"epoch must be >= 0, got {epoch}")
        self._epoch.fill_(int(epoch))

    def __getitem__(self, item) -> dict:
        sample = self._make(item)
        if get_worker_info() is None:
            return sample
        return ship(self, sample, [k for k in sample if k != "key"])

    def __getitems__(self, items) -> list[dict]:
        """The samples of one batch (the DataLoader calls this with a batch's indices); from a
        worker they travel together, as their collated batch (:mod:`kitti_prep.train.transport`)."""
        samples = [self._make(item) for item in items]
        if get_worker_info() is None or not samples:
            return samples
        return ship_batch(self, samples, [k for k in samples[0] if k != "key"])

    def _make(self, item) -> dict:
        index, position = item if isinstance(item, tuple) else (item, None)
        entropy = ([self.seed, self.epoch, int(index)] if position is None
                   else [self.seed, position])
        rng = np.random.default_rng(entropy)
        s = self.shards[int(index)]
        s = self._limit_instances(s)
        width = float(s["left"].shape[2])
        if self.crop is not None:
            H, W = s["left"].shape[1:3]
            top = int(rng.integers(0, H - self.crop[0] + 1))
            col = int(rng.integers(0, W - self.crop[1] + 1))
            s = crop_sample(s, top, col, self.crop)
        flipped = self.flip != "none" and rng.random() < self.flip_prob
        if flipped:
            s = flip_sample(s, self.flip)
        color = _IDENTITY_COLOR.copy()
        if self.color_aug:
            color = np.array([rng.uniform(0.8, 1.2), rng.uniform(0.8, 1.2),
                              rng.uniform(0.8, 1.2), rng.uniform(-0.1, 0.1)], np.float32)
        depth_frame = int(rng.integers(0, 3))
        sample = {
            "key": s["key"],
            "left": torch.from_numpy(s["left"]),
            "right": torch.from_numpy(s["right"]),
            "K": torch.from_numpy(np.asarray(s["K"], np.float32)),
            "baseline": torch.tensor(float(s["baseline"]), dtype=torch.float32),
            "width": torch.tensor(width, dtype=torch.float32),
            "T_src_tgt": torch.from_numpy(np.asarray(s["T_src_tgt"], np.float32)),
            "vo_ok": torch.from_numpy(np.asarray(s["vo_ok"], bool)),
            "instances": torch.from_numpy(s["instances"]),
            "instance_class": torch.from_numpy(s["instance_class"].astype(np.int64)),
            "color": torch.from_numpy(color),
            "flipped": torch.tensor(bool(flipped)),
            "depth_frame": torch.tensor(depth_frame, dtype=torch.int64),
        }
        return sample

    def _limit_instances(self, s: dict) -> dict:
        cls = np.asarray(s["instance_class"], np.int64)
        m = self.max_instances
        out = np.zeros(m, np.int64)
        out[: min(m, len(cls))] = cls[:m]
        s = dict(s, instance_class=out)
        if len(cls) > m and s["instances"].max(initial=0) > m:
            lab = s["instances"].copy()
            lab[lab > m] = 0
            s["instances"] = lab
        return s


class StepSampler(Sampler):
    """The sample stream of a training run, resumable at any step.

    Position ``p = step * batch + j`` of the stream is sample ``perm_e[p % n]`` of epoch
    ``e = p // n`` (``perm_e`` a permutation seeded by ``(seed, e)``), paired with a per-position
    seed for augmentation. Starting at ``start_step`` gives exactly the items a run from step 0
    would have seen from there on.

    Args:
        n: dataset length (> 0).
        batch: batch size.
        steps: last step (exclusive).
        start_step: first step.
        seed: stream seed.
    """

    def __init__(self, n: int, batch: int, steps: int, start_step: int = 0, seed: int = 0):
        if n <= 0:
            raise ConfigError("the dataset is empty: no triplets to train on")
        self.n, self.batch, self.steps, self.start, self.seed = n, batch, steps, start_step, seed

    def __len__(self) -> int:
        return max(0, self.steps - self.start) * self.batch

    def __iter__(self):
        perm_epoch, perm = -1, None
        for p in range(self.start * self.batch, self.steps * self.batch):
            e = p // self.n
            if e != perm_epoch:
                perm = np.random.default_rng([self.seed, e]).permutation(self.n)
                perm_epoch = e
            yield int(perm[p % self.n]), p


def to_float_images(batch: dict, device) -> tuple[torch.Tensor, torch.Tensor]:
    """Left and right frames as (B, 3, 3, H, W) float in [0, 1] on ``device`` (frame, RGB)."""
    out = []
    for name in ("left", "right"):
        x = batch[name].to(device, non_blocking=True)
        out.append(x.permute(0, 1, 4, 2, 3).float().div_(255.0))
    return out[0], out[1]


def color_augment(images: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
    """Apply per-sample brightness, contrast, saturation and hue changes.

    Args:
        images: (B, ..., 3, H, W) float RGB in [0, 1]; all images of a sample get the same change.
        params: (B, 4) ``(brightness, contrast, saturation, hue)``: factors around 1 for the first
            three and a hue rotation in turns (fractions of 360 degrees). ``(1, 1, 1, 0)`` is the
            identity.

    Returns:
        Augmented images, same shape, clamped to [0, 1].
    """
    if images.shape[-3] != 3:
        raise ShapeError(f"color_augment expects RGB on dim -3, got {tuple(images.shape)}")
    shape = (images.shape[0],) + (1,) * (images.ndim - 1)
    b, c, s, h = (params[:, i].to(images.dtype).view(shape) for i in range(4))
    x = images * b
    grey_w = torch.tensor([0.299, 0.587, 0.114], dtype=x.dtype, device=x.device).view(3, 1, 1)
    grey = (x * grey_w).sum(-3, keepdim=True)
    mean = grey.mean(dim=(-1, -2, -3), keepdim=True)
    x = (x - mean) * c + mean
    grey = (x * grey_w).sum(-3, keepdim=True)
    x = grey + (x - grey) * s
    # hue: rotate the chroma plane of YIQ
    yiq = torch.tensor([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]],
                       dtype=x.dtype, device=x.device)
    q = torch.einsum("ij,...jhw->...ihw", yiq, x)
    ang = 2 * torch.pi * h
    cos, sin = torch.cos(ang), torch.sin(ang)
    i2 = q[..., 1:2, :, :] * cos - q[..., 2:3, :, :] * sin
    q2 = q[..., 1:2, :, :] * sin + q[..., 2:3, :, :] * cos
    q = torch.cat([q[..., 0:1, :, :], i2, q2], dim=-3)
    x = torch.einsum("ij,...jhw->...ihw", torch.linalg.inv(yiq), q)
    return x.clamp(0.0, 1.0)
