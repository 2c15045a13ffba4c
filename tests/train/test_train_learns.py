"""A regression that stops the trainer from learning fails here, within CI's time.

The tiny configuration (ResNet-18 at base width 8, learning rate 1e-3 so that 300 steps are
enough) trains the depth stage on a tiny synthetic raw drive at 64x192; the stereo loss must
fall by a clear margin and the median error of the predicted disparity against the generator's
exact disparity must drop well below the untrained net's (measured: 0.71 -> 0.24). Full figures come from
``tests/bench/bench_learning.py``.
"""

import csv

import numpy as np
import pytest
import torch

from kitti_prep.train import ModelConfig, TrainConfig, TripletDataset, train
from kitti_prep.train.loop import load_networks

from .train_scene import save_untrained

NATIVE = (96, 320)
SIZE = (64, 192)
STEPS = 300


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    """One synthetic raw drive of 12 frames (exact ego-motion), built at 64x192."""
    from kitti_prep.build.builder import build
    from kitti_prep.stages.pipeline_config import load_pipeline
    from kitti_prep.synth import generate

    root = tmp_path_factory.mktemp("raw")
    generate("raw", root, sequences=1, frames=12, size=NATIVE, sensor_noise=False)
    out = tmp_path_factory.mktemp("shards")
    config = (load_pipeline("raw").with_stage_params("resize", size=list(SIZE))
              .with_stage_params("egomotion", source="gt"))
    build(config, root, out, masks=root / "masks_clean.json")
    return root, out


def _disparity_error(ckpt, root, shards) -> float:
    """Median relative disparity error of frame t against the generator's exact disparity,
    compared at the native size in shard pixels."""
    from kitti_prep.shards import ShardDataset
    from kitti_prep.synth import load_ground_truth

    depth_net, _, _ = load_networks(ckpt)
    errs = []
    with torch.no_grad():
        for s in ShardDataset(shards):
            seq, frame = s["key"].split("/")
            gt, valid = load_ground_truth(root, "raw", seq).disparity(int(frame))
            gt = gt * SIZE[1] / NATIVE[1]  # native pixels -> shard pixels (fx scales with W)
            small = valid
            left = torch.from_numpy(np.ascontiguousarray(s["left"][1])).permute(2, 0, 1)
            pred = depth_net(left.float()[None] / 255)[0]  # width fractions at the shard size
            pred = torch.nn.functional.interpolate(pred * SIZE[1], size=NATIVE, mode="bilinear",
                                                   align_corners=False)[0, 0].numpy()
            errs.append(np.abs(pred[small] - gt[small]) / gt[small])
    return float(np.median(np.concatenate(errs)))


def test_depth_stage_learns_stereo_on_a_tiny_drive(drive, tmp_path):
    root, shards = drive
    data = TripletDataset(shards, flip="swap", seed=0)
    cfg = TrainConfig(stage="depth", steps=STEPS, batch=2, save_every=STEPS, lr_depth=1e-3,
                      model=ModelConfig("resnet18", base_width=8, obj_width=4))
    result = train(data, tmp_path / "run", cfg, quiet=True)
    rows = list(csv.DictReader(open(result.log)))
    lrp = np.array([float(r["L_lrp"]) for r in rows])
    assert lrp[-30:].mean() < 0.7 * lrp[:30].mean()
    untrained = tmp_path / "untrained.pt"
    save_untrained(untrained, cfg.model, seed=cfg.seed)  # the same initial weights as the run
    before = _disparity_error(untrained, root, shards)
    after = _disparity_error(result.checkpoint, root, shards)
    assert after < 0.6 * before, (before, after)
