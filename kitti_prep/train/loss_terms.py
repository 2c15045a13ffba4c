"""The loss terms of one training step, each from a :class:`~kitti_prep.train.depth_pass.DepthPass`.

* :func:`stereo_terms`: ``L_lrp``, ``L_disp``, ``L_lr`` and ``L_hint`` (left-right
  photometric, smoothness, consistency, stereo hints; :func:`batch_hints` makes the hints);
* :func:`photometric_term`: ``L_p``, static pixels by the ego-motion, instance pixels by their
  pseudo motions;
* :func:`geometric_term`: ``L_gc`` (the paper's Eq. 5).

The per-pixel losses are in :mod:`kitti_prep.train.losses`; their weights in
:mod:`kitti_prep.train.loss_weights`; the forward pass that calls these in
:mod:`kitti_prep.train.objective`.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from kitti_prep.errors import ConfigError
from kitti_prep.train.depth_net import SCALES
from kitti_prep.train.depth_pass import DepthPass, downsample, scaled_intrinsics
from kitti_prep.train.hints import stereo_hints
from kitti_prep.train.loss_weights import GC_CENTRES, LossWeights
from kitti_prep.train.losses import (
    geometric_constraint_loss,
    instance_mean_points,
    instance_median_points,
    hint_loss,
    lr_consistency_loss,
    photometric_loss,
    right_left_loss,
    smoothness_loss,
    split_mean,
    stereo_error,
)
from kitti_prep.train.warp import pixel_transforms, warp


_CENTRE_FUNCTIONS = {"mean": instance_mean_points, "median": instance_median_points}
assert tuple(_CENTRE_FUNCTIONS) == GC_CENTRES
SOURCES = (0, 2)  # frame indices of t-1 and t+1 inside a triplet


def stereo_terms(left: torch.Tensor, right: torch.Tensor, dp: DepthPass, weights: LossWeights,
                 hints: torch.Tensor | None = None,
                 instances: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """``L_lrp`` (averaged over scales), ``L_disp`` (per-scale ``1 / 2**s``, averaged) and,
    with a right disparity map, ``L_lr`` (summed over scales, as monodepth's).

    With the right map (``dp.disp_right``; monodepth's loss) ``L_lrp`` adds the right view's
    photometric error and ``L_disp`` the right map's smoothness against the right image; both
    right-view terms and ``L_lr`` count only images whose second camera is on the right
    (positive baseline: unflipped or swapped samples).

    Args:
        left, right: (B, 3, 3, H, W) original stereo frames in [0, 1].
        dp: Depth-net's pass over ``dp.frames``.
        weights: which terms to compute (a zero weight skips one).
        hints: (F*B, 1, H, W) signed hint disparity of the left images in pixels, rows as
            ``dp``'s (:func:`kitti_prep.train.hints.stereo_hints`; 0 = none), or None; with
            ``weights.lambda_hint > 0`` they give ``L_hint``, averaged over the scales as
            ``L_lrp`` (each scale takes the nearest hint, in its own pixels).
        instances: (F*B, H, W) bool instance pixels of the left images, rows as ``dp``'s,
            to average apart from the rest in the left view of ``L_lrp`` and in ``L_hint``
            (``LossWeights.instance_stereo = "separate"``), or None.

    Returns:
        ``{"L_lrp": ..., "L_disp": ...}``, ``"L_lr"`` with a right map and ``"L_hint"`` with
        hints, scalars.
    """
    h, w = left.shape[-2:]
    imgs_l = left[:, dp.frames].transpose(0, 1).reshape(-1, 3, h, w)
    imgs_r = right[:, dp.frames].transpose(0, 1).reshape(-1, 3, h, w)
    two = dp.disp_right is not None
    use = dp.px_per_unit.view(-1) > 0 if two else None
    zero = left.new_zeros(())
    with_hints = hints is not None and weights.lambda_hint > 0
    lrp, smooth, lr, hint = zero, zero, zero, zero
    for s in SCALES:
        if weights.lambda_lrp > 0 or with_hints:
            size = dp.disp_px[s].shape[-2:]
            l_s, r_s = downsample(imgs_l, size), downsample(imgs_r, size)
            error, valid = stereo_error(l_s, r_s, dp.disp_px[s], weights.alpha)
            inst = None if instances is None else downsample(instances, size)[:, None]
            lrp = lrp + split_mean(error, valid, inst)
            if with_hints:
                hint = hint + _hint_term(l_s, r_s, dp, s, hints, error, valid, weights.alpha,
                                         inst)
            if two:
                lrp = lrp + right_left_loss(l_s, r_s, dp.disp_right_px[s], use, weights.alpha)
        if weights.lambda_disp > 0:
            img_s = F.interpolate(imgs_l, size=dp.disp[s].shape[-2:], mode="area")
            smooth = smooth + smoothness_loss(dp.disp[s], img_s) / 2**s
            if two:
                img_r = F.interpolate(imgs_r, size=dp.disp[s].shape[-2:], mode="area")
                smooth = smooth + smoothness_loss(dp.disp_right[s], img_r, use) / 2**s
        if two and weights.lambda_lr > 0:
            unit = dp.px_per_unit / 2**s  # pixels of this scale's own map
            lr = lr + lr_consistency_loss(dp.disp[s], dp.disp_right[s], dp.disp[s] * unit,
                                          dp.disp_right[s] * unit, use)
    out = {"L_lrp": lrp / len(SCALES), "L_disp": smooth / len(SCALES)}
    if two:
        out["L_lr"] = lr
    if with_hints:
        out["L_hint"] = hint / len(SCALES)
    return out


def _hint_term(left: torch.Tensor, right: torch.Tensor, dp: DepthPass, s: int,
               hints: torch.Tensor, error: torch.Tensor, valid: torch.Tensor,
               alpha: float, instances: torch.Tensor | None = None) -> torch.Tensor:
    """``L_hint`` at scale ``s`` (arguments as :func:`stereo_terms`; ``left``, ``right`` at the
    scale's size, ``error``, ``valid`` the prediction's :func:`stereo_error` there,
    ``instances`` (F*B, 1, h, w) at that size or None)."""
    size = tuple(error.shape[-2:])
    h = F.interpolate(hints, size=size, mode="nearest") * (size[1] / hints.shape[-1])
    hint_error, hint_valid = stereo_error(left, right, h, alpha)
    hint_valid = hint_valid & (h != 0)
    depth = dp.depth[s]
    # depth * |disparity| is fx * |baseline| in this map's pixels, the same at every pixel
    fxb = (depth * dp.disp_px[s].abs()).detach()
    hint_depth = fxb / h.abs().clamp(min=1e-6)
    return hint_loss(error, valid, hint_error, hint_valid, depth, hint_depth, instances)


def photometric_term(left: torch.Tensor, dp: DepthPass, K: torch.Tensor, T_ego: torch.Tensor,
                     table: torch.Tensor, labels_t: torch.Tensor, dynamic: torch.Tensor,
                     ego_ok: torch.Tensor | None, alpha: float, detach_dynamic: bool = True,
                     min_reprojection: bool = False) -> dict[str, torch.Tensor]:
    """``L_p``: frame t synthesised from t-1 and t+1, static and dynamic means, over scales.

    With ``detach_dynamic`` the depth of ``dynamic`` pixels is detached: their photometric
    error trains the instance motions, not Depth-net.

    Args:
        left: (B, 3, 3, H, W) original left frames.
        dp: Depth-net's pass (must include frame t).
        K: (B, 3, 3). T_ego: (B, 2, 4, 4) camera t -> s.
        table: (B, M, 2, 4, 4) per-instance-slot transform t -> s (``T_ego`` where unused).
        labels_t: (B, H, W) label map of frame t.
        dynamic: (B, 1, H, W) bool, pixels warped with an instance's pseudo motion.
        ego_ok: (B, 2) bool trust of each direction's ego-motion, or None to use all.
        alpha: SSIM weight.
        detach_dynamic: detach the depth of ``dynamic`` pixels.
        min_reprojection: monodepth2's minimum reprojection and auto-masking
            (:func:`~kitti_prep.train.losses.photometric_loss`).

    Returns:
        ``{"L_p", "L_p_static", "L_p_dynamic"}``, scalars.
    """
    b, _, _, h, w = left.shape
    out = {k: left.new_zeros(()) for k in ("L_p", "L_p_static", "L_p_dynamic")}
    for s in SCALES:
        d_t = dp.of_frame(1, s)
        size = tuple(d_t.shape[-2:])
        frames = downsample(left, size)
        lab = downsample(labels_t, size)
        dyn = downsample(dynamic, size)
        K_s = scaled_intrinsics(K, w / size[1])
        if detach_dynamic:  # instance pixels train ObjMotion-net only
            d_t = torch.where(dyn, d_t.detach(), d_t)
        synth, valid = [], []
        for k, src in enumerate(SOURCES):
            T_pix = pixel_transforms(T_ego[:, k], table[:, :, k], lab)
            im, ok = warp(frames[:, src], d_t, K_s, T_pix)
            if ego_ok is not None:
                ok = ok & (ego_ok[:, k].view(b, 1, 1, 1) | dyn)
            synth.append(im)
            valid.append(ok)
        sources = [frames[:, src] for src in SOURCES] if min_reprojection else None
        one = photometric_loss(frames[:, 1], synth, valid, dyn, alpha, sources)
        out = {k: out[k] + one[k] / len(SCALES) for k in out}
    return out


def geometric_term(dp: DepthPass, K: torch.Tensor, labels: torch.Tensor, pseudo: torch.Tensor,
                   batch_index: torch.Tensor, instance_id: torch.Tensor,
                   centre: str = "median", detach_depth: bool = True) -> torch.Tensor:
    """``L_gc`` over both directions (averaged), with Depth-net's depths detached (unless
    ``detach_depth`` is false: then it trains the instances' depths too).

    Args:
        dp: Depth-net's pass over frames t-1, t and t+1.
        K: (B, 3, 3). labels: (B, 3, H, W) label maps.
        pseudo: (N, 2, 4, 4) pseudo motions t -> t-1, t -> t+1.
        batch_index, instance_id: (N,) instances.
        centre: ``"mean"`` or ``"median"`` of each instance's points (:data:`GC_CENTRES`).

    Returns:
        Scalar.

    Raises:
        ConfigError: an unknown ``centre``.
    """
    if centre not in GC_CENTRES:
        raise ConfigError(f"unknown gc_centre {centre!r}; valid: {', '.join(GC_CENTRES)}")
    centres = _CENTRE_FUNCTIONS[centre]
    def depth(frame: int) -> torch.Tensor:
        d = dp.of_frame(frame)
        return d.detach() if detach_depth else d

    mean_t, n_t = centres(depth(1), K, labels[:, 1], batch_index, instance_id)
    gc = pseudo.new_zeros(())
    for k, src in enumerate(SOURCES):
        mean_s, n_s = centres(depth(src), K, labels[:, src], batch_index, instance_id)
        moved = (pseudo[:, k, :3, :3] @ mean_t[..., None])[..., 0] + pseudo[:, k, :3, 3]
        gc = gc + geometric_constraint_loss(moved, mean_s, (n_t > 0) & (n_s > 0), batch_index,
                                            labels.shape[0]) / 2
    return gc


def rigid_pixels(labels: torch.Tensor, classes: torch.Tensor) -> torch.Tensor:
    """Bool (B, F, H, W): the pixels of labels (B, F, H, W) whose id has a class (> 0) in
    classes (B, M); ids beyond M are already 0."""
    has_class = torch.cat([torch.zeros_like(classes[:, :1], dtype=torch.bool), classes > 0], 1)
    return torch.gather(has_class, 1, labels.flatten(1)).view(labels.shape)


def batch_hints(batch: dict, frames: list[int], pick: torch.Tensor | None,
                max_disparity: float) -> torch.Tensor:
    """Stereo hints (:func:`kitti_prep.train.hints.stereo_hints`) of the left frames that
    Depth-net runs on, from the batch's uint8 images.

    Args:
        batch: a collated batch (``left``, ``right`` (B, 3, H, W, 3) uint8, ``baseline`` (B,)
            and optionally ``width`` (B,)).
        frames: the triplet frames Depth-net ran on (ignored with ``pick``).
        pick: (B,) the one frame per sample of the depth stage, or None.
        max_disparity: Depth-net's range, a fraction of the full image width.

    Returns:
        (F*B, 1, H, W) float32 signed hint disparity in pixels, frame-major rows as
        :class:`DepthPass`'s.
    """
    left, right = batch["left"], batch["right"]
    b, w = left.shape[0], left.shape[3]
    width = batch["width"].float() if "width" in batch else torch.full((b,), float(w))
    if pick is not None:
        rows = torch.arange(b)
        pairs = [(left[rows, pick.cpu()], right[rows, pick.cpu()])]
    else:
        pairs = [(left[:, f], right[:, f]) for f in frames]
    return torch.cat([stereo_hints(l, r, batch["baseline"], max_disparity * width)
                      for l, r in pairs])
