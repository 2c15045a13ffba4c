"""ObjMotion-net: a pose-net-like stack that predicts one instance's 6-DoF motion both ways.

The layout is the pose network of Zhou et al. (SfMLearner) that the paper reuses: seven strided
convolutions with ReLU and no normalisation, a 1x1 prediction convolution and a spatial mean.
Input is one instance's masked triplet (9 channels: frames t-1, t, t+1, each multiplied by that
frame's mask of the instance). Output per instance and direction s in (t-1, t+1): translation
``(tx, ty, tz)`` in metres and Euler angles ``(rx, ry, rz)`` in radians, with ``R = Rz @ Ry @ Rx``
as in :func:`kitti_prep.geometry.matrix_from_euler`.

The masked triplet shows the object's motion relative to the camera; to tell the object's own
motion from the camera's, the net is also given the ego-motion: its 6-DoF vectors (t->t-1,
t->t+1; metres and radians, :func:`matrix_to_motion`) enter as 12 constant input channels
beside the image channels.

Two inputs (``input_mode``): ``"crop"`` (default) is the masked triplet cropped to the box
around the instance's three masks and resampled to :data:`CROP_SIZE`, with two more channels,
the viewing ray ``((u - cx) / fx, (v - cy) / fy)`` of every crop pixel, so the crop still says
where the object is and how large it looks (:func:`kitti_prep.train.instance_input.instance_crops`);
``"full"`` is the paper's whole masked image. A KITTI car covers well under 1 % of a 96x320
image, and in the whole image seven strided layers average it away; in the crop it fills the
input. The convolutions start with He-normal weights (fan-in, ReLU gain) and zero biases:
with torch's default initialisation (weights at a sixth of that variance, random biases) the
image's part of the signal fades through the seven layers, the biases' part does not, and
every instance reaches the prediction layer with about the same features
(``tests/bench/bench_objmotion_oracle.py`` measures both, and what each input learns when the
depth is exact).

The output is the object's *own* motion ``M`` in camera-t coordinates (where the instance's
points at t are at time s); the pseudo motion that warps its pixels, camera t -> camera s, is
``T_src_tgt[s] @ M`` (:func:`pseudo_motion`), and :func:`object_motion` inverts that. The
prediction layer starts at zero, so an untrained net says "static" (``M = I``), and the raw
outputs are scaled per component: translations by 1 (metres, KITTI objects move ~0.1-2 m per
frame, reachable by Adam at the paper's learning rate) and angles by 0.01 (SfMLearner's scale).
"""

from __future__ import annotations

import torch
from torch import nn

from kitti_prep.errors import ShapeError
from kitti_prep.train.warp import rigid_inverse

_CHANNELS = (16, 32, 64, 128, 256, 256, 256)
EGO_CHANNELS = 12
INPUT_MODES = ("crop", "full")
CROP_SIZE = (64, 128)  # (height, width): seven stride-2 layers reduce it to one cell
RAY_CHANNELS = 2
_KERNELS = (7, 5, 3, 3, 3, 3, 3)


class ObjMotionNet(nn.Module):
    """Per-instance motion regressor.

    Args:
        width: channels of the first layer (16 standard); later layers scale with it.
        translation_scale: factor on the raw translation outputs (1: metres).
        rotation_scale: factor on the raw angle outputs (0.01).
        input_mode: ``"crop"`` or ``"full"`` (module docstring).

    Input to :meth:`forward`: per instance the image channels, (N, 11, 64, 128) for ``"crop"``
    (9 masked RGB channels in [0, 1], zero outside the mask, then the 2 ray channels) or
    (N, 9, H, W) for ``"full"``, and the ego-motion vectors (N, 2, 6) of each instance's
    sample. Output: (N, 2, 6) float, the object's own motion: ``[..., :3]`` translation in
    metres, ``[..., 3:]`` Euler angles ``(rx, ry, rz)`` in radians; index 0 is t->t-1, index 1
    is t->t+1.

    Raises:
        ValueError: unknown ``input_mode``.
    """

    def __init__(self, width: int = 16, translation_scale: float = 1.0,
                 rotation_scale: float = 0.01, input_mode: str = "crop"):
        super().__init__()
        if input_mode not in INPUT_MODES:
            raise ValueError(f"input_mode must be one of {', '.join(INPUT_MODES)}, got "
                             f"{input_mode!r}")
        self.input_mode = input_mode
        self.image_channels = 9 + (RAY_CHANNELS if input_mode == "crop" else 0)
        layers, c_in = [], self.image_channels + EGO_CHANNELS
        for c, k in zip(_CHANNELS, _KERNELS):
            c_out = max(4, c * width // 16)
            conv = nn.Conv2d(c_in, c_out, k, 2, k // 2)
            nn.init.kaiming_normal_(conv.weight, nonlinearity="relu")
            nn.init.zeros_(conv.bias)
            layers += [conv, nn.ReLU(inplace=True)]
            c_in = c_out
        self.convs = nn.Sequential(*layers)
        self.pred = nn.Conv2d(c_in, 12, 1)
        nn.init.zeros_(self.pred.weight)
        nn.init.zeros_(self.pred.bias)
        scale = torch.tensor([translation_scale] * 3 + [rotation_scale] * 3)
        self.register_buffer("output_scale", scale, persistent=False)

    def forward(self, triplets: torch.Tensor, ego: torch.Tensor) -> torch.Tensor:
        c = self.image_channels
        if triplets.ndim != 4 or triplets.shape[1] != c:
            raise ShapeError(f"ObjMotionNet ({self.input_mode!r} input) expects (N, {c}, H, W), "
                             f"got {tuple(triplets.shape)}")
        if ego.shape != (triplets.shape[0], 2, 6):
            raise ShapeError(f"ObjMotionNet expects ego-motion vectors (N, 2, 6), got "
                             f"{tuple(ego.shape)}")
        n, _, h, w = triplets.shape
        planes = ego.reshape(n, EGO_CHANNELS, 1, 1).to(triplets.dtype).expand(n, EGO_CHANNELS, h, w)
        y = self.pred(self.convs(torch.cat([triplets, planes], 1))).mean(dim=(2, 3))
        return self.output_scale * y.view(-1, 2, 6)


def pseudo_motion(T_src_tgt: torch.Tensor, own: torch.Tensor) -> torch.Tensor:
    """The pseudo motion ``T_src_tgt @ own``: an object's points in camera t -> camera s.

    Args:
        T_src_tgt: ego-motion (..., 4, 4), maps camera t to camera s.
        own: the object's own motion (..., 4, 4), camera-t coordinates.

    Returns:
        (..., 4, 4).
    """
    return T_src_tgt @ own


def euler_to_matrix(angles: torch.Tensor) -> torch.Tensor:
    """``R = Rz(rz) @ Ry(ry) @ Rx(rx)`` (torch twin of ``geometry.matrix_from_euler``).

    Args:
        angles: (..., 3) radians ``(rx, ry, rz)``.

    Returns:
        Rotations (..., 3, 3), same dtype.
    """
    cx, cy, cz = torch.cos(angles).unbind(-1)
    sx, sy, sz = torch.sin(angles).unbind(-1)
    rows = [
        cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx,
        sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx,
        -sy, cy * sx, cy * cx,
    ]
    return torch.stack(rows, dim=-1).view(*angles.shape[:-1], 3, 3)


def matrix_to_motion(T: torch.Tensor) -> torch.Tensor:
    """4x4 rigid transforms to 6-DoF vectors ``(tx, ty, tz, rx, ry, rz)`` (inverse of
    :func:`motion_to_matrix` for ``|ry| < pi/2``).

    Args:
        T: (..., 4, 4).

    Returns:
        (..., 6), metres and radians.
    """
    R = T[..., :3, :3]
    ry = torch.asin((-R[..., 2, 0]).clamp(-1.0, 1.0))
    rx = torch.atan2(R[..., 2, 1], R[..., 2, 2])
    rz = torch.atan2(R[..., 1, 0], R[..., 0, 0])
    return torch.cat([T[..., :3, 3], torch.stack([rx, ry, rz], -1)], -1)


def motion_to_matrix(motion: torch.Tensor) -> torch.Tensor:
    """6-DoF vectors ``(tx, ty, tz, rx, ry, rz)`` to 4x4 transforms ``[R | t]``.

    Args:
        motion: (..., 6), metres and radians.

    Returns:
        (..., 4, 4) transforms, same dtype.
    """
    if motion.shape[-1] != 6:
        raise ShapeError(f"motion must have shape (..., 6), got {tuple(motion.shape)}")
    R = euler_to_matrix(motion[..., 3:])
    top = torch.cat([R, motion[..., :3, None]], dim=-1)
    bottom = torch.zeros(*motion.shape[:-1], 1, 4, dtype=motion.dtype, device=motion.device)
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], dim=-2)


def object_motion(T_src_tgt: torch.Tensor, pseudo: torch.Tensor) -> torch.Tensor:
    """The object's own motion in camera-t coordinates, ``inv(T_src_tgt) @ pseudo``.

    Args:
        T_src_tgt: ego-motion (..., 4, 4), maps camera t to camera s.
        pseudo: pseudo object motion (..., 4, 4), maps the object's points in camera t to camera s.

    Returns:
        (..., 4, 4): where the object's points (camera-t coordinates at time t) are at time s, in
        camera-t coordinates.
    """
    return rigid_inverse(T_src_tgt) @ pseudo
