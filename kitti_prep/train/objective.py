"""One training step: one forward pass of the networks, then each loss term from it.

Stages (the paper's schedule):

- ``depth``: Depth-net alone on one left image per sample (the batch's ``depth_frame``, frame t
  without it); ``L_lrp + lambda_disp * L_disp (+ lambda_lr * L_lr) + lambda_hint * L_hint``
  with the paper's pre-training ``lambda_disp = 0.5``.
- ``joint``: both networks; Depth-net runs on the left images of t-1, t and t+1 (the depths at
  t-1 and t+1 feed ``L_gc``); ``lambda_p L_p + lambda_lrp L_lrp + lambda_disp L_disp
  (+ lambda_lr L_lr) + lambda_hint L_hint + lambda_gc L_gc``.
- ``objmotion``: Depth-net frozen (eval mode, no gradient); ``lambda_p L_p + lambda_gc L_gc``.

This module is the forward pass (:func:`forward_losses`) that joins the pieces, each in a module
of its own: the weights and switches of each stage (:mod:`kitti_prep.train.loss_weights`),
Depth-net's pass over the batch (:mod:`kitti_prep.train.depth_pass`), ObjMotion-net's input
and pseudo motions (:mod:`kitti_prep.train.instance_input`) and the loss terms
(:mod:`kitti_prep.train.loss_terms`).

Units and normalisation follow monodepth / GeoNet (README, "Training"): Depth-net predicts
disparity as a fraction of the image width (:mod:`kitti_prep.train.depth_net`); by default
(``scale_mode="pyramid"``) each scale's disparity is compared against the images
area-downsampled to its size, with the intrinsics scaled to match (monodepth, GeoNet;
``"upsample"`` upsamples every scale to the input size first, as monodepth2 does); ``L_lrp``
and ``L_p`` are averaged over the four scales; ``L_disp`` is the edge-aware smoothness of the
width-normalised disparity at each scale's own size, weighted by ``1 / 2**s`` and averaged over
the scales the same way, so ``lambda_disp`` has monodepth's meaning. As in monodepth, Depth-net
predicts the right image's disparity beside the left's (``ModelConfig.disparity_maps = 2``):
``L_lrp`` then reconstructs both views, ``L_disp`` smooths both maps and ``L_lr`` (weight
``lambda_lr = 1``, monodepth's ``alpha_lr``; summed over the scales) ties them; a mirrored sample
(negative baseline: its second camera is on the left) has no right view, so these right-view
parts count 0 for it. ``L_hint`` (weight ``lambda_hint = 1``; :mod:`kitti_prep.train.hints`)
pulls the left map towards OpenCV semi-global matching's disparity at the pixels where that
disparity explains the left image better, at every scale the way ``L_lrp`` is computed: the
photometric loss has local minima that a matcher searching every disparity does not get stuck
in (Watson et al. 2019's depth hints). Every term is a mean over
the batch's images of a per-image mean, so data-parallel training over processes is exact
(:mod:`kitti_prep.train.distributed`).

ObjMotion-net predicts each instance's own motion ``M`` (camera-t coordinates, identity at
initialisation); the pseudo motion that warps the instance's pixels is ``T_src_tgt[s] @ M``, so an
untrained ObjMotion-net explains every object as static. On instance pixels, where depth and
object motion trade off against each other in one image, ``L_p``'s gradient reaches
ObjMotion-net only (the depth there is detached; stereo fixes it). ``L_gc`` (Eq. 5) compares the pseudo
motion applied to the instance's mean 3D point at t with its mean 3D point at s; the depths in it
are detached, so ``L_gc`` supervises ObjMotion-net only and never pulls Depth-net. A source
direction whose ego-motion is flagged untrusted (``vo_ok`` false) contributes no static pixels
to ``L_p`` when ``use_vo_ok`` is set.
"""

from __future__ import annotations

import torch

from kitti_prep.errors import ConfigError
from kitti_prep.train.data import color_augment, to_float_images
from kitti_prep.train.depth_net import DepthNet
from kitti_prep.train.depth_pass import run_depth_net
from kitti_prep.train.instance_input import pseudo_motions, select_instances
from kitti_prep.train.loss_terms import (batch_hints, geometric_term, photometric_term,
                                         rigid_pixels, stereo_terms)
from kitti_prep.train.loss_weights import STAGES, LossWeights
from kitti_prep.train.objmotion_net import ObjMotionNet


def forward_losses(batch: dict, depth_net: DepthNet, obj_net: ObjMotionNet | None, stage: str,
                   weights: LossWeights, device="cpu") -> tuple[dict[str, torch.Tensor], dict]:
    """Run the networks on a collated batch and return every loss term of the stage.

    Args:
        batch: a collated batch from :class:`~kitti_prep.train.data.TripletDataset`.
        depth_net, obj_net: the networks (``obj_net`` may be None for the ``depth`` stage).
        stage: ``"depth"``, ``"joint"`` or ``"objmotion"``.
        weights: loss weights (:func:`~kitti_prep.train.loss_weights.stage_weights`).
        device: where the batch is moved.

    Returns:
        ``(terms, extra)``: ``terms`` maps the names of
        :data:`~kitti_prep.train.loss_weights.LOSS_TERMS` that the stage
        computes to scalar tensors (``total`` is the weighted sum); ``extra`` holds the
        full-resolution depth of frame t ``depth_t`` (B, 1, H, W; in the ``depth`` stage, of
        the sample's ``depth_frame`` when the batch has one), the pseudo motions
        ``pseudo_motion`` (N, 2, 4, 4, camera t -> camera s), the objects' own motions
        ``object_motion`` (camera-t coordinates; both None without instances) and the instance
        index tensors ``batch_index``, ``instance_id``.

    Raises:
        ConfigError: unknown stage, or no ObjMotion-net for a stage that needs one.
    """
    if stage not in STAGES:
        raise ConfigError(f"unknown stage {stage!r}; valid: {', '.join(STAGES)}")
    if stage != "depth" and obj_net is None:
        raise ConfigError(f"stage {stage!r} needs an ObjMotion-net")
    left, right = to_float_images(batch, device)  # (B, 3, 3, H, W)
    b, _, _, h, w = left.shape
    K = batch["K"].to(device)
    baseline = batch["baseline"].to(device)
    width = batch["width"].to(device) if "width" in batch else left.new_full((b,), float(w))
    T_ego = batch["T_src_tgt"].to(device)
    classes = batch["instance_class"].to(device)
    labels = batch["instances"].to(device).long()
    labels = labels.masked_fill(labels > classes.shape[1], 0)  # ids without a class slot
    aug_left = color_augment(left, batch["color"].to(device))

    frames = [0, 1, 2]
    inst_labels = labels
    if stage == "depth":  # one stereo pair per sample: the drawn frame (t without one)
        pick = batch.get("depth_frame", torch.ones(b, dtype=torch.long)).to(left.device)
        rows = torch.arange(b, device=left.device)
        left, right, aug_left = (x[rows, pick][:, None] for x in (left, right, aug_left))
        inst_labels = labels[rows, pick][:, None]
        frames = [0]
    dp = run_depth_net(depth_net, aug_left, K, baseline, width, frames, stage == "objmotion",
                       weights.scale_mode)
    hints = None
    if weights.lambda_hint > 0:
        hints = batch_hints(batch, frames, pick if stage == "depth" else None,
                            depth_net.max_disparity).to(left.device)
    terms: dict[str, torch.Tensor] = {}
    if weights.lambda_lrp > 0 or weights.lambda_disp > 0 or hints is not None or (
            weights.lambda_lr > 0 and dp.disp_right is not None):
        instances = None
        if weights.instance_stereo == "separate":  # (F*B, H, W), frame-major as dp's rows
            instances = rigid_pixels(inst_labels[:, frames], classes).transpose(0, 1).flatten(0, 1)
        terms.update(stereo_terms(left, right, dp, weights, hints, instances))
    extra: dict = {"depth_t": dp.of_frame(0 if stage == "depth" else 1)}
    if stage != "depth":
        bi, ii = select_instances(labels[:, 1], classes, weights.max_instances_per_batch)
        m = classes.shape[1]
        table = T_ego[:, None].expand(b, m, 2, 4, 4).clone()  # (B, M, 2, 4, 4)
        dynamic_id = torch.zeros(b, m + 1, dtype=torch.bool, device=left.device)
        own = pseudo = None
        if len(bi):
            own, pseudo = pseudo_motions(obj_net, aug_left, labels, K, T_ego, bi, ii)
            table = table.index_put((bi, ii - 1), pseudo)
            dynamic_id[bi, ii] = True
        extra.update(pseudo_motion=pseudo, object_motion=own, batch_index=bi, instance_id=ii)
        lab_t = labels[:, 1]
        dynamic = dynamic_id[torch.arange(b, device=left.device)[:, None], lab_t.reshape(b, -1)]
        dynamic = dynamic.view(b, 1, h, w)
        ego_ok = batch["vo_ok"].to(device).bool() if weights.use_vo_ok else None
        p_depth = stage == "joint" and weights.instance_depth in ("joint", "photometric")
        gc_depth = stage == "joint" and weights.instance_depth == "joint"
        terms.update(photometric_term(left, dp, K, T_ego, table, lab_t, dynamic, ego_ok,
                                      weights.alpha, not p_depth, weights.min_reprojection))
        terms["L_gc"] = (geometric_term(dp, K, labels, pseudo, bi, ii, weights.gc_centre,
                                        not gc_depth) if len(bi) else left.new_zeros(()))

    total = left.new_zeros(())
    for name, lam in (("L_p", weights.lambda_p), ("L_lrp", weights.lambda_lrp),
                      ("L_disp", weights.lambda_disp), ("L_lr", weights.lambda_lr),
                      ("L_hint", weights.lambda_hint), ("L_gc", weights.lambda_gc)):
        if name in terms and lam > 0:
            total = total + lam * terms[name]
    terms["total"] = total
    return terms, extra
