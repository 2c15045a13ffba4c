"""The moving average of the weights: its recursion, checkpoints, resume, predict and --init."""

import pytest
import torch
from torch import nn

from kitti_prep.errors import ConfigError
from kitti_prep.train.checkpoint import load_checkpoint
from kitti_prep.train.ema import WeightAverage, warmed_decay
from kitti_prep.train.loop import load_networks, train
from kitti_prep.train.run_config import ModelConfig, TrainConfig
from .train_scene import SceneDataset

TINY = ModelConfig("resnet18", base_width=4, obj_width=4)


@pytest.mark.parametrize("decay, updates, want", [
    (0.999, 1, 0.1), (0.999, 11, 0.55), (0.999, 91, 0.91), (0.999, 100000, 0.999),
    (0.5, 1, 0.1), (0.5, 100, 0.5), (0.0, 50, 0.0),
])
def test_warmed_decay(decay, updates, want):
    assert warmed_decay(decay, updates) == pytest.approx(want)


def test_weight_average_follows_its_recursion_and_copies_integer_buffers():
    net = nn.Sequential(nn.Linear(2, 2), nn.BatchNorm1d(2))
    avg = WeightAverage({"net": net}, decay=0.9)
    w = [net[0].weight.detach().clone()]
    for value in (1.0, 2.0, 3.0):
        with torch.no_grad():
            net[0].weight.fill_(value)
        net[1].num_batches_tracked += 1
        avg.update()
        w.append(net[0].weight.detach().clone())
    want = w[0]
    for n in (1, 2, 3):
        d = warmed_decay(0.9, n)
        want = d * want + (1 - d) * w[n]
    assert torch.allclose(avg.state_dict()["net"]["0.weight"], want)
    assert avg.state_dict()["net"]["1.num_batches_tracked"] == 3
    assert avg.state_dict()["updates"] == 3


@pytest.mark.parametrize("decay", [1.0, -0.1])
def test_weight_average_refuses_a_decay_outside_0_1(decay):
    with pytest.raises(ValueError, match=rf"decay must be in \[0, 1\), got {decay}"):
        WeightAverage({"net": nn.Linear(1, 1)}, decay)


def _cfg(**kw):
    base = dict(stage="depth", steps=3, batch=1, save_every=1, model=TINY, ema_decay=0.9)
    base.update(kw)
    return TrainConfig(**base)


def test_checkpoints_hold_the_average_of_the_steps_weights(tmp_path):
    run = tmp_path / "run"
    train(SceneDataset(n=2), run, _cfg(), quiet=True)
    torch.manual_seed(0)  # what the run's networks were drawn from
    want = TINY.build()[0].state_dict()
    for n in (1, 2, 3):
        raw = load_checkpoint(run / f"checkpoint-{n}.pt")["depth_net"]
        d = warmed_decay(0.9, n)
        want = {k: d * v + (1 - d) * raw[k] if v.dtype.is_floating_point else raw[k]
                for k, v in want.items()}
    ema = load_checkpoint(run / "checkpoint-3.pt")["ema"]
    assert ema["updates"] == 3 and ema["decay"] == 0.9
    for k, v in want.items():
        assert torch.allclose(ema["depth_net"][k], v, atol=1e-6), k
    raw = load_checkpoint(run / "checkpoint-3.pt")["depth_net"]
    assert any(not torch.equal(ema["depth_net"][k], raw[k])
               for k in raw if raw[k].dtype.is_floating_point)  # an average, not the last step


def test_predictions_and_init_use_the_average(tmp_path):
    first = train(SceneDataset(n=2), tmp_path / "d", _cfg(), quiet=True)
    ckpt = load_checkpoint(first.checkpoint)
    depth_net, _, _ = load_networks(first.checkpoint)
    for k, v in depth_net.state_dict().items():
        assert torch.equal(v, ckpt["ema"]["depth_net"][k]), k
    frozen = train(SceneDataset(n=2), tmp_path / "o", _cfg(stage="objmotion", steps=1,
                                                           ema_decay=0.0),
                   init=first.checkpoint, quiet=True)
    started = load_checkpoint(frozen.checkpoint)["depth_net"]  # Depth-net frozen: as it began
    for k, v in started.items():
        assert torch.equal(v, ckpt["ema"]["depth_net"][k]), k


def test_resume_continues_the_average_bit_exactly(tmp_path):
    data = SceneDataset(n=3)
    straight = train(data, tmp_path / "a", _cfg(steps=4, stage="joint"), quiet=True)
    train(data, tmp_path / "b", _cfg(steps=2, stage="joint"), quiet=True)
    resumed = train(data, tmp_path / "b", _cfg(steps=4, stage="joint"), resume=True, quiet=True)
    a, b = load_checkpoint(straight.checkpoint), load_checkpoint(resumed.checkpoint)
    for part in ("depth_net", "objmotion_net"):
        for k in a[part]:
            assert torch.equal(a[part][k], b[part][k]), k
            assert torch.equal(a["ema"][part][k], b["ema"][part][k]), k
    assert a["ema"]["updates"] == b["ema"]["updates"] == 4


@pytest.mark.parametrize("decay", [1.0, -0.5])
def test_train_rejects_an_ema_decay_outside_0_1(tmp_path, decay):
    with pytest.raises(ConfigError, match=rf"ema_decay must be in \[0, 1\), got {decay}"):
        train(SceneDataset(n=1), tmp_path / "r", _cfg(ema_decay=decay), quiet=True)


def test_without_ema_checkpoints_hold_no_average(tmp_path):
    run = train(SceneDataset(n=1), tmp_path / "r", _cfg(steps=1, ema_decay=0.0), quiet=True)
    assert "ema" not in load_checkpoint(run.checkpoint)
