"""Stereo-matching hints for the stereo loss: OpenCV semi-global matching on each training pair.

The photometric stereo loss has local minima: from its initial guess a net can settle on a
too-small disparity that the loss cannot leave, most of all on large, near objects whose true
disparity is tens of pixels away. On the learning benchmark's training drives
(``tests/bench/bench_learning.py``, 96 drives x 4 frames, no hints) Depth-net's disparity on
objects nearer than 4 m stayed at 0.83 of the truth after 2250 steps, although the photometric
error at the true disparity was lower on 94 % of those pixels (0.013 against 0.096). A
classical stereo matcher searches every disparity and does not get stuck, so its disparity is
a *hint*: where it explains the image better than the prediction, the prediction is pulled
towards it (``L_hint``, :func:`kitti_prep.train.losses.hint_loss`); where it does not, it is
ignored. This is the "depth hints" idea of Watson et al. (ICCV 2019), computed here on the fly
with one ``cv2.StereoSGBM`` setting instead of their fused, precomputed ones. The same matcher
got 82 % of those near-object pixels with 17 % D1 outliers (about 3 ms per 96x320 pair).

Hints are made from the images exactly as the losses see them (after crop and flip), so a
flipped or mirrored sample needs no special geometry: a sample whose second camera is on the
left (``"mirror"``, negative baseline) is matched mirrored back and its map mirrored again.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import torch

from kitti_prep.errors import ShapeError

BLOCK_SIZE = 3
"""SGBM matching window (pixels, odd)."""


def sgbm_disparity(left: np.ndarray, right: np.ndarray, max_disparity: float) -> np.ndarray:
    """Left-image disparity of a rectified pair by semi-global matching.

    The images are padded on the left by the search range (edge pixels repeated), so that the
    left columns get a disparity too (OpenCV leaves the first ``numDisparities`` columns
    without one); :func:`kitti_prep.train.losses.hint_loss` drops the bad ones by their
    photometric error.

    Args:
        left, right: (H, W, 3) uint8 RGB, the right camera to the right of the left one.
        max_disparity: largest disparity searched, pixels (rounded up to a multiple of 16).

    Returns:
        (H, W) float32 disparity in pixels (left pixel ``u`` matches right pixel ``u - d``),
        0 where the matcher found none.

    Raises:
        ShapeError: images of other shapes or of different sizes.
    """
    if left.ndim != 3 or left.shape[2] != 3 or left.shape != right.shape:
        raise ShapeError(f"sgbm_disparity expects two (H, W, 3) images of one size, got "
                         f"{left.shape} and {right.shape}")
    n = max(16, 16 * math.ceil(max_disparity / 16))
    grey = [cv2.copyMakeBorder(cv2.cvtColor(np.ascontiguousarray(x), cv2.COLOR_RGB2GRAY),
                               0, 0, n, 0, cv2.BORDER_REPLICATE) for x in (left, right)]
    area = 3 * BLOCK_SIZE * BLOCK_SIZE
    matcher = cv2.StereoSGBM_create(minDisparity=0, numDisparities=n, blockSize=BLOCK_SIZE,
                                    P1=8 * area, P2=32 * area, uniquenessRatio=10,
                                    mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)
    disp = matcher.compute(grey[0], grey[1])[:, n:].astype(np.float32) / 16.0
    disp[disp <= 0] = 0.0
    return disp


def stereo_hints(left: torch.Tensor, right: torch.Tensor, baseline: torch.Tensor,
                 max_disparity: torch.Tensor) -> torch.Tensor:
    """Hints of a batch of stereo pairs as the losses see them.

    Args:
        left, right: (N, H, W, 3) uint8 RGB tensors (a batch's ``left``/``right`` frames,
            channels last).
        baseline: (N,) metres; negative where the second camera is on the left (a mirrored
            sample), whose pair is matched mirrored back.
        max_disparity: (N,) largest disparity searched per pair, pixels.

    Returns:
        (N, 1, H, W) float32 signed disparity in pixels (the sign of ``baseline``, as the
        losses' ``disp_px``), 0 where there is no hint.
    """
    out = np.zeros((left.shape[0], 1) + tuple(left.shape[1:3]), np.float32)
    lefts, rights = left.cpu().numpy(), right.cpu().numpy()
    for i, (l_img, r_img) in enumerate(zip(lefts, rights)):
        mirrored = float(baseline[i]) < 0
        if mirrored:
            l_img, r_img = cv2.flip(l_img, 1), cv2.flip(r_img, 1)
        d = sgbm_disparity(l_img, r_img, float(max_disparity[i]))
        out[i, 0] = -cv2.flip(d, 1) if mirrored else d
    return torch.from_numpy(out)
