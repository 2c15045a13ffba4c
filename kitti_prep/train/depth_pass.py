"""Depth-net's pass over a batch: disparity at every scale, in width units and pixels, and depth.

:func:`run_depth_net` runs Depth-net on the left images it needs (one frame in the ``depth``
stage, t-1, t and t+1 in the others) and returns a :class:`DepthPass`, with the images and
intrinsics each scale is compared against (:func:`downsample`, :func:`scaled_intrinsics`).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from kitti_prep.errors import ConfigError
from kitti_prep.train.depth_net import SCALES, DepthNet, disparity_to_depth
from kitti_prep.train.loss_weights import SCALE_MODES


@dataclass
class DepthPass:
    """Depth-net's output on the frames of a batch, with what the losses need beside it.

    Attributes:
        frames: triplet frames the net ran on (``[1]`` or ``[0, 1, 2]``), frame-major in the
            tensors below (rows ``k * B .. (k + 1) * B`` are frame ``frames[k]``).
        disp: per scale, (F*B, 1, H/2**s, W/2**s) width-normalised disparity.
        disp_px: per scale, signed disparity in pixels of the map's own size (negative where
            the baseline is negative, i.e. after a mirror flip): (F*B, 1, H/2**s, W/2**s) in
            ``"pyramid"`` mode, upsampled to (F*B, 1, H, W) in ``"upsample"`` mode.
        depth: per scale, depth in metres, same sizes as ``disp_px``.
        disp_right, disp_right_px: the right image's maps as ``disp`` and ``disp_px`` (a
            Depth-net with ``disparity_maps=2``), else None.
        px_per_unit: (F*B, 1, 1, 1) signed pixels of the full-size map per unit of
            width-normalised disparity (``sign * width``; divide by ``2**s`` at scale s).
    """

    frames: list[int]
    disp: list[torch.Tensor]
    disp_px: list[torch.Tensor]
    depth: list[torch.Tensor]
    disp_right: list[torch.Tensor] | None = None
    disp_right_px: list[torch.Tensor] | None = None
    px_per_unit: torch.Tensor | None = None

    def of_frame(self, frame: int, scale: int = 0) -> torch.Tensor:
        """(B, 1, H, W) depth of one triplet frame at one scale."""
        b = self.depth[scale].shape[0] // len(self.frames)
        k = self.frames.index(frame)
        return self.depth[scale][k * b:(k + 1) * b]


def run_depth_net(depth_net: DepthNet, images: torch.Tensor, K: torch.Tensor,
                  baseline: torch.Tensor, width: torch.Tensor, frames: list[int],
                  frozen: bool, scale_mode: str = "pyramid") -> DepthPass:
    """Depth-net on the chosen frames of a batch, converted to pixels and metres.

    Args:
        depth_net: the network.
        images: (B, 3, 3, H, W) augmented left frames.
        K: (B, 3, 3); baseline: (B,) metres; width: (B,) full image width in pixels.
        frames: which triplet frames to run on.
        frozen: run without gradient.
        scale_mode: ``"pyramid"`` (maps at their own sizes) or ``"upsample"``.

    Returns:
        A :class:`DepthPass`.
    """
    if scale_mode not in SCALE_MODES:
        raise ConfigError(f"unknown scale_mode {scale_mode!r}; valid: {', '.join(SCALE_MODES)}")
    b, _, _, h, w = images.shape
    net_in = images[:, frames].transpose(0, 1).reshape(-1, 3, h, w)
    with torch.set_grad_enabled(not frozen and torch.is_grad_enabled()):
        maps = depth_net(net_in)
    nf = len(frames)
    fx, base, wid = K[:, 0, 0].repeat(nf), baseline.repeat(nf), width.repeat(nf)
    sign = torch.where(base < 0, -1.0, 1.0).to(images.dtype).view(-1, 1, 1, 1)
    per_unit = sign * wid.view(-1, 1, 1, 1).to(images.dtype)

    upsample = scale_mode == "upsample"

    def for_loss(d: torch.Tensor) -> torch.Tensor:  # the map the photometric terms compare
        return F.interpolate(d, size=(h, w), mode="bilinear", align_corners=False) if upsample else d

    disp = [m[:, :1] for m in maps]
    sized = [for_loss(d) for d in disp]
    disp_px = [d * per_unit / (1 if upsample else 2**s) for s, d in zip(SCALES, sized)]
    depth = [disparity_to_depth(d, fx, base, wid) for d in sized]
    right = right_px = None
    if maps[0].shape[1] == 2:
        right = [m[:, 1:] for m in maps]
        right_px = [for_loss(d) * per_unit / (1 if upsample else 2**s)
                    for s, d in zip(SCALES, right)]
    return DepthPass(frames, disp, disp_px, depth, right, right_px, per_unit)


def downsample(images: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Area-downsampled images (or nearest-downsampled label maps), any leading dims.

    Args:
        images: (..., C, H, W) float images, or (..., H, W) integer label maps.
        size: target (height, width).

    Returns:
        The same leading dims at ``size``; the input itself when it already has that size.
    """
    if tuple(images.shape[-2:]) == tuple(size):
        return images
    if not images.is_floating_point():
        lead = images.shape[:-2]
        x = images.reshape(-1, 1, *images.shape[-2:]).float()
        return F.interpolate(x, size=size, mode="nearest").to(images.dtype).reshape(*lead, *size)
    lead = images.shape[:-3]
    x = images.reshape(-1, *images.shape[-3:])
    return F.interpolate(x, size=size, mode="area").reshape(*lead, images.shape[-3], *size)


def scaled_intrinsics(K: torch.Tensor, factor: float) -> torch.Tensor:
    """``K`` (B, 3, 3) of images downsampled by ``factor``: the torch twin of
    :func:`kitti_prep.geometry.scale_intrinsics` for a batch on the device (pixel centres at
    integers, ``x' = (x + 0.5) / factor - 0.5``)."""
    if factor == 1:
        return K
    S = K.new_tensor([[1 / factor, 0, 0.5 / factor - 0.5], [0, 1 / factor, 0.5 / factor - 0.5],
                      [0, 0, 1]])
    return S @ K
