"""Data-parallel training on CPU (gloo, 2 processes) equals a one-process run on the same batch."""

import csv
import os
import socket

import pytest
import torch
import torch.multiprocessing as mp

from kitti_prep.errors import ConfigError
from kitti_prep.train.checkpoint import load_checkpoint
from kitti_prep.train.data import StepSampler
from kitti_prep.train.distributed import Context, GlobalBatchNorm2d, RankSampler, sync_batchnorm
from kitti_prep.train.loop import train
from kitti_prep.train.run_config import ModelConfig, TrainConfig
from .train_scene import SceneDataset

TINY = ModelConfig("resnet18", base_width=8, obj_width=4)


class MixedScenes(SceneDataset):
    """Analytic samples; every third has no instance, so ranks differ in what they train."""

    def __getitem__(self, item):
        s = super().__getitem__(item)
        index = item[0] if isinstance(item, tuple) else item
        if index % 3 == 2:
            s = dict(s, instances=torch.zeros_like(s["instances"]),
                     instance_class=torch.zeros_like(s["instance_class"]))
        return s


def _config(stage):
    return TrainConfig(stage=stage, steps=3, batch=4, lr_depth=1e-3, lr_objmotion=1e-3,
                       save_every=3, model=TINY)


def _rank_main(rank, world, port, out, stage):
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), WORLD_SIZE=str(world),
                      RANK=str(rank), LOCAL_RANK=str(rank))
    torch.set_num_threads(1)
    try:
        train(MixedScenes(n=5), out, _config(stage), quiet=True)
    finally:
        torch.distributed.destroy_process_group()


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("stage", ["depth", "joint"])
def test_two_processes_train_exactly_like_one(tmp_path, stage):
    single = train(MixedScenes(n=5), tmp_path / "one", _config(stage), quiet=True)
    mp.start_processes(_rank_main, args=(2, _free_port(), tmp_path / "two", stage), nprocs=2,
                       start_method="spawn")
    a, b = load_checkpoint(single.checkpoint), load_checkpoint(tmp_path / "two" / "checkpoint.pt")
    # Adam divides by the root of the squared gradients, so where a gradient is float rounding
    # noise (near zero) its sign, and so a whole step (lr 1e-3) of that weight, is noise too:
    # some weights (0.16 % in the joint stage, where the right disparity map's small
    # consistency gradients add near-zero ones) may differ by up to two steps, while the logged
    # losses of the first step agree to 1e-7. A rank that trained on its own half-batch would
    # differ almost everywhere.
    off, total = 0, 0
    for net in ("depth_net", "objmotion_net"):
        for name, value in a[net].items():
            if value.is_floating_point():
                diff = (value - b[net][name]).abs()
                assert float(diff.max()) <= 2.5e-3, (net, name)
                off += int((diff > 2e-4 + 1e-3 * b[net][name].abs()).sum())
                total += value.numel()
    assert off <= 2e-3 * total, f"{off} of {total} weights differ"
    rows_a = list(csv.DictReader(open(single.log)))
    rows_b = list(csv.DictReader(open(tmp_path / "two" / "log.csv")))
    assert len(rows_a) == len(rows_b) == 3
    for step, (ra, rb) in enumerate(zip(rows_a, rows_b)):
        # step 1 is the same computation split in two; later steps follow weights that the
        # noise above moved
        rel = 1e-5 if step == 0 else 5e-3
        for term in ("total", "L_lrp", "L_disp", "L_lr", "L_p", "L_gc"):
            if ra[term]:
                assert float(ra[term]) == pytest.approx(float(rb[term]), rel=rel, abs=1e-6)
    assert (tmp_path / "two" / "checkpoint-3.pt").is_file()  # rank 0 wrote the history


def test_rank_sampler_splits_each_global_batch_and_keeps_sample_seeds():
    base = StepSampler(n=7, batch=4, steps=3, seed=1)
    whole = list(base)
    parts = [list(RankSampler(base, 4, Context(rank=r, world=2))) for r in range(2)]
    assert len(parts[0]) == len(parts[1]) == 6
    for step in range(3):
        assert parts[0][2 * step:2 * step + 2] + parts[1][2 * step:2 * step + 2] == \
            whole[4 * step:4 * step + 4]
    with pytest.raises(ConfigError, match="--batch 3 does not split over 2 processes"):
        RankSampler(StepSampler(n=7, batch=3, steps=1), 3, Context(rank=0, world=2))


def test_sync_batchnorm_keeps_weights_and_is_plain_batchnorm_alone():
    net = torch.nn.Sequential(torch.nn.Conv2d(3, 4, 3), torch.nn.BatchNorm2d(4))
    with torch.no_grad():
        net[1].weight.uniform_()
        net[1].running_mean.uniform_()
    ref = {k: v.clone() for k, v in net.state_dict().items()}
    x = torch.rand(2, 3, 8, 8)
    y_ref = net(x)
    sync_batchnorm(net, "cpu")
    assert isinstance(net[1], GlobalBatchNorm2d)
    for k, v in net.state_dict().items():
        if k != "1.running_mean" and k != "1.running_var" and k != "1.num_batches_tracked":
            assert torch.equal(v, ref[k])
    assert torch.allclose(net(x), y_ref)  # no process group: the ordinary BatchNorm
