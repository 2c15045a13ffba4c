"""The bundled trainer (the only package that imports torch): Depth-net and ObjMotion-net of
Dai et al., "Self-supervised Object Motion and Depth Estimation from Video", trained from shards.

- :class:`TripletDataset` (data.py): shards as tensors, flips that keep the geometry, colour jitter.
- :class:`DepthNet` (depth_net.py, resnet.py), :class:`ObjMotionNet` (objmotion_net.py).
- warp.py (view synthesis), losses.py (the per-pixel losses); one step's forward pass in
  objective.py, from depth_pass.py (Depth-net's pass), instance_input.py (ObjMotion-net's input),
  loss_terms.py (L_p, L_lrp, L_disp, L_lr, L_hint, L_gc) and loss_weights.py (each stage's).
- :func:`train` (loop.py: checkpoints, resume, CSV log) with :class:`TrainConfig` and
  :class:`ModelConfig` (run_config.py), :func:`predict` (predict.py: preds.h5).

Usage::

    from kitti_prep.train import TrainConfig, ModelConfig, TripletDataset, train, predict

    data = TripletDataset("shards/raw", subset="train", flip="swap")
    cfg = TrainConfig(stage="depth", steps=20000, model=ModelConfig(encoder="resnet50"))
    result = train(data, "runs/depth", cfg)
    predict(result.checkpoint, "shards/flow2015", "preds.h5")

Without torch, importing this package raises :class:`TorchMissingError` (a
:class:`~kitti_prep.errors.KittiPrepError` and a ``ModuleNotFoundError``) whose message says
``pip install 'kitti-prep[train]'``.
"""

from kitti_prep.errors import TORCH_INSTALL_HINT as INSTALL_HINT
from kitti_prep.errors import TorchMissingError

try:
    import torch  # noqa: F401 - every module below needs it
except ModuleNotFoundError as exc:  # a broken torch install keeps its own error
    if exc.name != "torch":
        raise
    raise TorchMissingError(f"kitti_prep.train needs torch ({exc}); install it with "
                            f"{INSTALL_HINT}", name="torch") from None

from kitti_prep.train.data import FLIPS, StepSampler, TripletDataset, color_augment, flip_sample
from kitti_prep.train.depth_net import DepthNet, disparity_to_depth
from kitti_prep.train.loop import load_networks, train
from kitti_prep.train.loss_weights import LOSS_TERMS, STAGES, stage_weights
from kitti_prep.train.objective import forward_losses
from kitti_prep.train.objmotion_net import ObjMotionNet, motion_to_matrix, object_motion
from kitti_prep.train.predict import PRED_DATASETS, PredictReport, predict
from kitti_prep.train.run_config import ModelConfig, TrainConfig, TrainResult

__all__ = [
    "FLIPS",
    "INSTALL_HINT",
    "LOSS_TERMS",
    "PRED_DATASETS",
    "STAGES",
    "DepthNet",
    "ModelConfig",
    "ObjMotionNet",
    "PredictReport",
    "StepSampler",
    "TorchMissingError",
    "TrainConfig",
    "TrainResult",
    "TripletDataset",
    "color_augment",
    "flip_sample",
    "forward_losses",
    "load_networks",
    "motion_to_matrix",
    "object_motion",
    "predict",
    "disparity_to_depth",
    "stage_weights",
    "train",
]
