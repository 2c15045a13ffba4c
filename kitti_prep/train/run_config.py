"""A training run's settings: the networks (:class:`ModelConfig`), the run (:class:`TrainConfig`)
and what a run returns (:class:`TrainResult`).

Every field is also a ``kitti-prep train`` flag (``kitti_prep/commands/train.py``); a run folder's
``config.json`` records them. The loop that runs them is :mod:`kitti_prep.train.loop`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import torch

from kitti_prep.errors import ConfigError
from kitti_prep.train.depth_net import DepthNet
from kitti_prep.train.loss_weights import GC_CENTRES, STAGES
from kitti_prep.train.objmotion_net import INPUT_MODES, ObjMotionNet
from kitti_prep.train.resnet import ENCODERS


@dataclass
class ModelConfig:
    """Architecture of the two networks (stored in every checkpoint).

    Attributes:
        encoder: ``"resnet18"`` or ``"resnet50"``.
        base_width: encoder stem width (64 standard; small values for tests).
        obj_width: first-layer width of ObjMotion-net (16 standard).
        max_disparity, init_disparity: Depth-net's largest and initial disparity, fractions of
            the image width (:class:`~kitti_prep.train.depth_net.DepthNet`).
        coarse_to_fine: how Depth-net's scales build on each other (``"residual"``,
            ``"concat"`` or ``"none"``; :mod:`kitti_prep.train.depth_net`).
        obj_input: ObjMotion-net's image input, ``"crop"`` (the instance's box, default) or
            ``"full"`` (the paper's whole masked image; :mod:`kitti_prep.train.objmotion_net`).
        disparity_maps: Depth-net's maps per image, 2 (left and right, monodepth's: the stereo
            loss reconstructs both views and ``L_lr`` ties them; default) or 1 (left only).
    """

    encoder: str = "resnet50"
    base_width: int = 64
    obj_width: int = 16
    max_disparity: float = 0.3
    init_disparity: float = 0.03
    coarse_to_fine: str = "residual"
    obj_input: str = "crop"
    disparity_maps: int = 2

    def build(self) -> tuple[DepthNet, ObjMotionNet]:
        """Fresh networks of this architecture (random weights)."""
        if self.encoder not in ENCODERS:
            raise ConfigError(f"unknown encoder {self.encoder!r}; valid: {', '.join(ENCODERS)}")
        depth = DepthNet(self.encoder, self.base_width, self.max_disparity, self.init_disparity,
                         self.coarse_to_fine, self.disparity_maps)
        if self.obj_input not in INPUT_MODES:
            raise ConfigError(f"unknown obj_input {self.obj_input!r}; valid: "
                              f"{', '.join(INPUT_MODES)}")
        return depth, ObjMotionNet(self.obj_width, input_mode=self.obj_input)


@dataclass
class TrainConfig:
    """Settings of a training run.

    Attributes:
        stage: ``"depth"``, ``"joint"`` or ``"objmotion"``.
        steps: total steps of the run (a resume continues up to it).
        batch: batch size (2 in the paper).
        lr_depth, lr_objmotion: Adam learning rates (1e-4 and 2e-4).
        betas: Adam betas (0.9, 0.999).
        lr_halve_at: steps after which both learning rates are halved (each once), e.g.
            ``(2700, 3600)`` for 4500 steps as monodepth halves at epochs 30 and 40 of 50;
            empty: constant rates (:func:`learning_rate_factor`). Absolute steps, so a run
            stopped at ``k`` and resumed to ``steps`` follows the same schedule.
        lambda_disp: smoothness weight (None: the paper's values, 0.5 for the depth stage
            (pre-training) and 25 for joint).
        lambda_gc: geometric-constraint weight (None: 1; 0 is the paper's ablation without L_gc).
        lambda_hint: weight of ``L_hint``, the stereo matcher's hints
            (:mod:`kitti_prep.train.hints`; None: 1 in the depth and joint stages; 0: off).
        gc_centre: the instance centre of ``L_gc``, ``"median"`` (default) or ``"mean"`` (the
            paper's Eq. 5; :class:`~kitti_prep.train.loss_weights.LossWeights` says why).
        instance_stereo, instance_depth, min_reprojection: the loss switches of
            :class:`~kitti_prep.train.loss_weights.LossWeights` (defaults ``"pooled"``,
            ``"detached"``, False).
        ema_decay: decay per step of a moving average of the weights that checkpoints keep
            and predictions use (:mod:`kitti_prep.train.ema`; 0.999 averages about the last
            1000 steps); 0: none (the paper's).
        seed: seed of the weights and of the sample stream.
        workers: DataLoader worker processes.
        device: ``"cpu"`` or ``"cuda"``.
        save_every: steps between checkpoints (and one at the end).
        encoder_weights: torchvision-format ResNet weights (local file) for Depth-net's encoder
            at the start of a fresh run (ignored on resume and with ``init``).
        model: network architecture.
    """

    stage: str = "depth"
    steps: int = 1000
    batch: int = 2
    lr_depth: float = 1e-4
    lr_objmotion: float = 2e-4
    betas: tuple[float, float] = (0.9, 0.999)
    lr_halve_at: tuple[int, ...] = ()
    lambda_disp: float | None = None
    lambda_gc: float | None = None
    lambda_hint: float | None = None
    gc_centre: str = "median"
    instance_stereo: str = "pooled"
    instance_depth: str = "detached"
    min_reprojection: bool = False
    ema_decay: float = 0.0
    seed: int = 0
    workers: int = 0
    device: str = "cpu"
    save_every: int = 500
    encoder_weights: str | None = None
    model: ModelConfig = field(default_factory=ModelConfig)

    def validate(self) -> None:
        """Raise ConfigError for values that cannot run."""
        if self.stage not in STAGES:
            raise ConfigError(f"unknown stage {self.stage!r}; valid: {', '.join(STAGES)}")
        for name in ("steps", "batch", "save_every"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        if any(int(s) != s or s < 1 for s in self.lr_halve_at):
            raise ConfigError(f"lr_halve_at steps must be whole numbers >= 1, got "
                              f"{list(self.lr_halve_at)}")
        if self.gc_centre not in GC_CENTRES:
            raise ConfigError(f"unknown gc_centre {self.gc_centre!r}; valid: "
                              f"{', '.join(GC_CENTRES)}")
        if not 0.0 <= self.ema_decay < 1.0:
            raise ConfigError(f"ema_decay must be in [0, 1), got {self.ema_decay}")
        if self.workers < 0:
            raise ConfigError(f"workers must be >= 0, got {self.workers}")
        if self.device not in ("cpu", "cuda"):
            raise ConfigError(f"device must be 'cpu' or 'cuda', got {self.device!r}")
        if self.device == "cuda" and not torch.cuda.is_available():
            raise ConfigError("--device cuda requested but torch sees no CUDA device; "
                              "use --device cpu")


@dataclass
class TrainResult:
    """What a finished :func:`train` call left behind.

    Attributes:
        step: steps done in total.
        checkpoint: path of the latest checkpoint.
        log: path of the CSV log.
        last: loss terms of the last step (floats).
    """

    step: int
    checkpoint: Path
    log: Path
    last: dict[str, float]
