"""The loss weights and switches of each training stage (the paper's schedule).

:func:`stage_weights` gives a stage's :class:`LossWeights`; the names of the stages, the loss
terms and the switches' values are the constants below. The forward pass that uses them is
:mod:`kitti_prep.train.objective`; the terms themselves are :mod:`kitti_prep.train.loss_terms`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from kitti_prep.errors import ConfigError


STAGES = ("depth", "joint", "objmotion")
"""The training stages (``TrainConfig.stage``), not the build pipeline's processing stages."""


LOSS_TERMS = ("total", "L_p", "L_p_static", "L_p_dynamic", "L_lrp", "L_disp", "L_lr", "L_hint",
              "L_gc")


SCALE_MODES = ("pyramid", "upsample")


GC_CENTRES = ("mean", "median")


PRETRAIN_LAMBDA_DISP = 0.5


INSTANCE_STEREO = ("pooled", "separate")


INSTANCE_DEPTH = ("detached", "joint", "photometric")


@dataclass
class LossWeights:
    """Loss weights and switches of a stage.

    Attributes:
        lambda_p, lambda_lrp, lambda_disp, lambda_gc: weights of the four losses.
        lambda_lr: weight of monodepth's left-right consistency ``L_lr`` (1, monodepth's
            ``alpha_lr``); it applies when Depth-net predicts the right map too
            (``ModelConfig.disparity_maps = 2``), which also adds the right view to ``L_lrp``
            and its smoothness to ``L_disp``.
        lambda_hint: weight of ``L_hint``, the pull towards a stereo matcher's disparity where
            it explains the left image better than the prediction
            (:mod:`kitti_prep.train.hints`; 1 as in Watson et al. 2019, 0: the paper's loss
            alone). It applies wherever ``L_lrp`` does.
        alpha: SSIM weight inside the photometric error (0.85).
        use_vo_ok: drop static pixels of directions with untrusted ego-motion from ``L_p``.
        max_instances_per_batch: most instances fed to ObjMotion-net per step (the rest are
            warped as static).
        scale_mode: how the photometric losses use the coarse scales: ``"pyramid"`` (monodepth,
            GeoNet: each scale's disparity against images downsampled to its size, so coarse
            scales see blurred images and find large disparities) or ``"upsample"``
            (monodepth2: every scale's disparity upsampled to the input size).
        gc_centre: the instance centre that ``L_gc`` compares: the coordinate-wise
            ``"median"`` of its 3D points (default) or their ``"mean"`` (the paper's Eq. 5). A
            noisy mask spills onto the background, where a predicted depth can be hundreds of
            metres: on the learning benchmark's training triplets the translation that the mean
            teaches was off by 1.23 m (median over instances; 85.6 m on average) against 0.96 m
            (2.45 m) for the median, and with exact depth 0.46 against 0.16 m
            (``tests/bench/bench_gc_target.py``).
        instance_stereo: how ``L_lrp``'s left view and ``L_hint`` average an image's
            instance pixels: ``"pooled"`` with every other pixel (monodepth's; an object
            covering 5 % of the image gets 5 % of the loss), or ``"separate"``: a mean over the
            instance pixels and one over the rest, summed, as ``L_p`` treats its dynamic and
            static pixels (a swapped sample has no instances and counts one mean).
        instance_depth: whether ``L_p`` and ``L_gc`` train Depth-net on instance pixels:
            ``"detached"`` (their depth is detached there; ObjMotion-net alone learns from
            them), ``"joint"`` (the paper's: depth and object motion learn together through
            both) or ``"photometric"`` (``L_p`` trains depth there, ``L_gc``'s depths stay
            detached, so ``L_gc`` cannot shrink or grow the objects to fit the motion).
        min_reprojection: ``L_p`` with monodepth2's per-pixel minimum over the sources and
            auto-masking of static pixels (:func:`~kitti_prep.train.losses.photometric_loss`)
            instead of the mean over the sources.
    """

    lambda_p: float = 1.0
    lambda_lrp: float = 1.0
    lambda_disp: float = 25.0
    lambda_gc: float = 1.0
    lambda_lr: float = 1.0
    lambda_hint: float = 1.0
    alpha: float = 0.85
    use_vo_ok: bool = True
    max_instances_per_batch: int = 32
    scale_mode: str = "pyramid"
    gc_centre: str = "median"
    instance_stereo: str = "pooled"
    instance_depth: str = "detached"
    min_reprojection: bool = False

    def as_dict(self) -> dict:
        return asdict(self)


def stage_weights(stage: str, lambda_disp: float | None = None,
                  lambda_gc: float | None = None, gc_centre: str = "median",
                  lambda_hint: float | None = None, instance_stereo: str = "pooled",
                  instance_depth: str = "detached",
                  min_reprojection: bool = False) -> LossWeights:
    """The paper's weights for a stage.

    ``lambda_disp`` defaults to the paper's pre-training value 0.5 for the ``depth`` stage (it
    pre-trains Depth-net from scratch) and to its KITTI value 25 for the ``joint`` stage. With
    25 from the very first step, a network trained from scratch can settle on a flat disparity
    map (the smoothness gradient is coherent while the photometric one is still noise): on the
    synthetic raw drives of an earlier ``tests/bench/bench_learning.py`` configuration (16 drives
    x 10 frames, 96x320, independent scale heads) the depth stage stayed at the initial constant
    with 25 and reached D1-all 39.6 % after 750 steps with 0.5.

    Args:
        stage: ``"depth"``, ``"joint"`` or ``"objmotion"``.
        lambda_disp: smoothness weight (None: 0.5 for ``depth``, 25 for ``joint``).
        lambda_gc: geometric-constraint weight (None: 1; 0 gives the paper's ablation).
        gc_centre: ``L_gc``'s instance centre (:data:`GC_CENTRES`).
        lambda_hint: ``L_hint``'s weight (None: 1 where ``L_lrp`` applies; 0 switches it off).
        instance_stereo, instance_depth, min_reprojection: the switches of
            :class:`LossWeights` (:data:`INSTANCE_STEREO`, :data:`INSTANCE_DEPTH`).

    Raises:
        ConfigError: unknown stage, centre or switch value, or a negative weight.
    """
    if stage not in STAGES:
        raise ConfigError(f"unknown stage {stage!r}; valid: {', '.join(STAGES)}")
    for name, value in (("lambda_disp", lambda_disp), ("lambda_gc", lambda_gc),
                        ("lambda_hint", lambda_hint)):
        if value is not None and value < 0:
            raise ConfigError(f"{name} must be >= 0, got {value}")
    if gc_centre not in GC_CENTRES:
        raise ConfigError(f"unknown gc_centre {gc_centre!r}; valid: {', '.join(GC_CENTRES)}")
    for name, value, valid in (("instance_stereo", instance_stereo, INSTANCE_STEREO),
                               ("instance_depth", instance_depth, INSTANCE_DEPTH)):
        if value not in valid:
            raise ConfigError(f"unknown {name} {value!r}; valid: {', '.join(valid)}")
    w = LossWeights(gc_centre=gc_centre, instance_stereo=instance_stereo,
                    instance_depth=instance_depth, min_reprojection=bool(min_reprojection))
    if stage == "objmotion":
        w.lambda_lrp = w.lambda_disp = w.lambda_lr = w.lambda_hint = 0.0
    if stage == "depth":
        w.lambda_p = w.lambda_gc = 0.0
        w.lambda_disp = PRETRAIN_LAMBDA_DISP
    if lambda_disp is not None and stage != "objmotion":
        w.lambda_disp = float(lambda_disp)
    if lambda_gc is not None and stage != "depth":
        w.lambda_gc = float(lambda_gc)
    if lambda_hint is not None and stage != "objmotion":
        w.lambda_hint = float(lambda_hint)
    return w
