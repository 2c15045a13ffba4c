"""Depth-net: ResNet encoder, upsampling decoder with skips, disparity at four scales.

The decoder follows the monocular-depth lineage the paper builds on (monodepth, GeoNet,
monodepth2): at each of five levels a 3x3 convolution, nearest-neighbour upsampling by 2,
concatenation with the encoder feature of the same stride, and a second 3x3 convolution, each
followed by ELU (no normalisation in the decoder, as in monodepth and monodepth2). Prediction
layers (3x3 convolution + sigmoid) sit at strides 1, 2, 4 and 8 (scales 0..3).

Units, as in monodepth (Godard et al. 2017): the network predicts **disparity as a fraction of
the image width**, ``disp = max_disparity * sigmoid(x)`` with ``max_disparity = 0.3``, so the
disparity in pixels is ``disp * width`` and the depth is ``fx * |baseline| / (disp * width)``
(:func:`disparity_to_depth`). ``width`` is the width of the *full* image the intrinsics belong
to (the shard width), not of a training crop: a crop changes neither ``fx`` nor a pixel's
disparity, so the same scene point gets the same target whether it is seen in a crop or not.
The prediction biases start at ``init_disparity`` (0.03 of the width, about 10 m on KITTI at
192x640), on the steep part of the sigmoid rather than in its flat tail.

Coarse to fine (``coarse_to_fine="residual"``, the default): each finer scale predicts a
correction of the coarser scale's logit upsampled bilinearly, so scale 0 starts from, and keeps,
what the coarse scales found. With four independent heads (``"none"``) the coarse heads find the
scene's disparity within a few hundred steps (their images are blurred, so the photometric basin
is wide) while the full-resolution head, whose basin is about a pixel, can stay at its initial
constant for a thousand steps or more: measured on the synthetic drives of
``tests/bench/bench_learning.py`` (96 drives x 4 frames, 96x320, base width 16), scale 0 stayed
flat (D1-all 93 %) until step ~1350 with ``"none"`` and fell from the first hundred steps with
``"residual"``. monodepth and GeoNet pass the coarse disparity forward as an extra decoder
input (``"concat"``); on the same data that stayed on the plateau as ``"none"`` did (its
weights on the extra channel start random, so they carry no coarse-to-fine prior).

Two maps (``disparity_maps=2``, monodepth's choice): from the left image alone the net predicts
the left *and* the right image's disparity, so that the stereo loss can reconstruct both views
and tie them with a left-right consistency term (:func:`kitti_prep.train.loss_terms.stereo_terms`).
Predictions use the left map; the right one exists for the loss.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from kitti_prep.errors import ConfigError, ShapeError
from kitti_prep.train.resnet import ResNetEncoder

SCALES = (0, 1, 2, 3)
MAX_DISPARITY = 0.3
COARSE_TO_FINE = ("residual", "concat", "none")
_MEAN, _STD = 0.45, 0.225


def disparity_to_depth(disp: torch.Tensor, fx: torch.Tensor, baseline: torch.Tensor,
                       width: torch.Tensor | float) -> torch.Tensor:
    """Depth of a width-normalised disparity map.

    Args:
        disp: (B, 1, H, W) disparity as a fraction of the full image width, > 0.
        fx: (B,) focal length of the full image, pixels.
        baseline: (B,) stereo baseline, metres (its sign is ignored).
        width: (B,) or a float: width in pixels of the full image ``fx`` belongs to.

    Returns:
        (B, 1, H, W) depth in metres, ``fx * |baseline| / (disp * width)``.
    """
    b = disp.shape[0]
    fxb = (fx * baseline.abs()).to(disp.dtype).view(b, 1, 1, 1)
    w = torch.as_tensor(width, dtype=disp.dtype, device=disp.device).reshape(-1, 1, 1, 1)
    return fxb / (disp * w).clamp(min=1e-6)


def _conv_elu(c_in: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(nn.ReflectionPad2d(1), nn.Conv2d(c_in, c_out, 3), nn.ELU(inplace=True))


class DepthNet(nn.Module):
    """Single-image disparity network.

    Args:
        encoder: ``"resnet50"`` (paper) or ``"resnet18"`` (CPU).
        base_width: encoder stem width (64 standard); the decoder widths scale with it.
        max_disparity: largest disparity the sigmoid covers, as a fraction of the image width
            (0.3 as in monodepth).
        init_disparity: disparity (fraction of the width) that the untrained net predicts
            everywhere; the prediction biases are set to it (with ``"residual"`` the coarsest
            head's, the finer ones' at 0, and every head's weights start at a tenth of the
            default, so that the map each scale inherits and its corrections start small).
        coarse_to_fine: ``"residual"`` (finer logits correct the upsampled coarser logit),
            ``"concat"`` (the upsampled coarser disparity is an extra decoder input, as in
            monodepth and GeoNet) or ``"none"`` (independent heads); module docstring.
        disparity_maps: 1 (the left image's disparity) or 2 (left and right, monodepth's; the
            right map's head starts as the left one's).

    Input to :meth:`forward`: images (B, 3, H, W) float in [0, 1] (RGB); H and W multiples of
    32, at least 64.
    Output: list of four disparity maps, scale s of shape (B, disparity_maps, H / 2**s,
    W / 2**s) (channel 0 the left image's, channel 1 the right image's), values in
    ``(0, max_disparity)``, fractions of the full image width.

    Raises:
        ConfigError: bad disparity range or encoder settings.
    """

    def __init__(self, encoder: str = "resnet18", base_width: int = 64,
                 max_disparity: float = MAX_DISPARITY, init_disparity: float = 0.03,
                 coarse_to_fine: str = "residual", disparity_maps: int = 1):
        super().__init__()
        if disparity_maps not in (1, 2):
            raise ConfigError(f"disparity_maps must be 1 or 2, got {disparity_maps}")
        self.disparity_maps = disparity_maps
        if coarse_to_fine not in COARSE_TO_FINE:
            raise ConfigError(f"unknown coarse_to_fine {coarse_to_fine!r}; valid: "
                              f"{', '.join(COARSE_TO_FINE)}")
        self.coarse_to_fine = coarse_to_fine
        if not 0 < max_disparity <= 1:
            raise ConfigError(f"max_disparity must be in (0, 1], got {max_disparity}")
        if not 0 < init_disparity < max_disparity:
            raise ConfigError(f"init_disparity {init_disparity} must lie inside "
                              f"(0, max_disparity {max_disparity})")
        self.max_disparity = float(max_disparity)
        self.encoder = ResNetEncoder(encoder, base_width)
        enc = self.encoder.channels
        dec = [max(4, c * base_width // 64) for c in (16, 32, 64, 128, 256)]
        self.up0 = nn.ModuleList()
        self.up1 = nn.ModuleList()
        for i in range(4, -1, -1):
            c_in = enc[-1] if i == 4 else dec[i + 1]
            self.up0.append(_conv_elu(c_in, dec[i]))
            c_skip = enc[i - 1] if i > 0 else 0
            c_disp = disparity_maps if (coarse_to_fine == "concat" and i < 3) else 0
            self.up1.append(_conv_elu(dec[i] + c_skip + c_disp, dec[i]))
        self.heads = nn.ModuleList(
            nn.Sequential(nn.ReflectionPad2d(1), nn.Conv2d(dec[s], disparity_maps, 3))
            for s in SCALES)
        p = init_disparity / max_disparity
        for s, head in enumerate(self.heads):
            if coarse_to_fine != "residual":
                nn.init.constant_(head[1].bias, math.log(p / (1.0 - p)))
                continue
            # every scale inherits the coarsest map, and a finer head is a correction of it:
            # small weights, so the untrained map is near p at every scale
            with torch.no_grad():
                head[1].weight.mul_(0.1)
            nn.init.constant_(head[1].bias, math.log(p / (1.0 - p)) if s == SCALES[-1] else 0.0)
        with torch.no_grad():  # the right map starts as the left one
            for head in self.heads:
                head[1].weight[1:] = head[1].weight[:1]

    def forward(self, images: torch.Tensor) -> list[torch.Tensor]:
        if images.ndim != 4 or images.shape[1] != 3:
            raise ShapeError(f"DepthNet expects images (B, 3, H, W), got {tuple(images.shape)}")
        h, w = images.shape[-2:]
        if h % 32 or w % 32 or min(h, w) < 64:
            raise ShapeError(f"DepthNet needs H and W divisible by 32 and >= 64, got {h}x{w}")
        feats = self.encoder((images - _MEAN) / _STD)
        x = feats[-1]
        out: list[torch.Tensor | None] = [None] * len(SCALES)
        coarser = None  # the logit of the scale above, for "residual"
        for k, i in enumerate(range(4, -1, -1)):
            x = F.interpolate(self.up0[k](x), scale_factor=2.0, mode="nearest")
            if i > 0:
                x = torch.cat([x, feats[i - 1]], dim=1)
            if self.coarse_to_fine == "concat" and i < 3:
                x = torch.cat([x, F.interpolate(out[i + 1], scale_factor=2.0, mode="bilinear",
                                                align_corners=False) / self.max_disparity], dim=1)
            x = self.up1[k](x)
            if i in SCALES:
                logit = self.heads[i](x)
                if self.coarse_to_fine == "residual" and coarser is not None:
                    logit = logit + F.interpolate(coarser, scale_factor=2.0, mode="bilinear",
                                                  align_corners=False)
                coarser = logit
                out[i] = self.max_disparity * torch.sigmoid(logit)
        return out  # type: ignore[return-value]
