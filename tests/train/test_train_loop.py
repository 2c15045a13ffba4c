"""The training loop: checkpoints, bit-exact resume, the CSV log, --init, and its errors."""

import csv
from dataclasses import replace

import pytest
import torch

from kitti_prep.errors import CheckpointError, ConfigError
from kitti_prep.train.checkpoint import load_checkpoint
from kitti_prep.train.loop import CSV_COLUMNS, learning_rate_factor, load_networks, train
from kitti_prep.train.run_config import ModelConfig, TrainConfig
from .train_scene import SceneDataset

TINY = ModelConfig("resnet18", base_width=4, obj_width=4)


def _cfg(**kw):
    base = dict(stage="joint", steps=4, batch=2, save_every=2, model=TINY)
    base.update(kw)
    return TrainConfig(**base)


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.reader(fh))


def test_train_resume_continues_bit_exactly(tmp_path):
    data = SceneDataset(n=3)
    straight = train(data, tmp_path / "a", _cfg(batch=1), quiet=True)
    train(data, tmp_path / "b", _cfg(batch=1, steps=2), quiet=True)
    resumed = train(data, tmp_path / "b", _cfg(batch=1), resume=True, quiet=True)
    assert resumed.step == straight.step == 4
    a, b = load_checkpoint(straight.checkpoint), load_checkpoint(resumed.checkpoint)
    for net in ("depth_net", "objmotion_net"):
        assert a[net].keys() == b[net].keys()
        for k in a[net]:
            assert torch.equal(a[net][k], b[net][k]), k
    assert _rows(straight.log) == _rows(resumed.log)  # same losses, same rows, no duplicates
    state_a, state_b = a["optimizer"]["state"], b["optimizer"]["state"]
    assert all(torch.equal(state_a[i]["exp_avg"], state_b[i]["exp_avg"]) for i in state_a)


def test_train_writes_every_loss_term_per_step(tmp_path):
    result = train(SceneDataset(n=2), tmp_path / "run", _cfg(steps=2, stage="depth"), quiet=True)
    rows = _rows(result.log)
    assert tuple(rows[0]) == CSV_COLUMNS and len(rows) == 3
    row = dict(zip(rows[0], rows[1]))
    assert float(row["L_lrp"]) > 0 and float(row["L_disp"]) > 0 and row["L_gc"] == ""
    assert (tmp_path / "run" / "config.json").is_file()
    ckpt = load_checkpoint(result.checkpoint)
    assert ckpt["step"] == 2 and ckpt["stage"] == "depth" and ckpt["model"]["base_width"] == 4


def test_train_objmotion_stage_leaves_depth_net_unchanged(tmp_path):
    data = SceneDataset(n=2)
    first = train(data, tmp_path / "d", _cfg(steps=1, stage="depth"), quiet=True)
    second = train(data, tmp_path / "o", _cfg(steps=2, stage="objmotion"), init=first.checkpoint,
                   quiet=True)
    a, b = load_checkpoint(first.checkpoint), load_checkpoint(second.checkpoint)
    for k in a["depth_net"]:
        assert torch.equal(a["depth_net"][k], b["depth_net"][k]), k
    assert any(not torch.equal(a["objmotion_net"][k], b["objmotion_net"][k])
               for k in a["objmotion_net"])
    depth_net, obj_net, _ = load_networks(second.checkpoint)
    assert not depth_net.training and not obj_net.training


def test_train_refuses_to_overwrite_a_run(tmp_path):
    train(SceneDataset(n=1), tmp_path / "run", _cfg(steps=1, stage="depth"), quiet=True)
    with pytest.raises(ConfigError, match="already holds a checkpoint; pass --resume"):
        train(SceneDataset(n=1), tmp_path / "run", _cfg(steps=1, stage="depth"), quiet=True)
    with pytest.raises(CheckpointError, match="of stage 'depth', not 'joint'"):
        train(SceneDataset(n=1), tmp_path / "run", _cfg(steps=2), resume=True, quiet=True)


def test_train_rejects_bad_settings(tmp_path):
    with pytest.raises(ConfigError, match="unknown stage 'pose'"):
        train(SceneDataset(n=1), tmp_path / "r", _cfg(stage="pose"), quiet=True)
    with pytest.raises(ConfigError, match="batch must be >= 1"):
        train(SceneDataset(n=1), tmp_path / "r", _cfg(batch=0), quiet=True)
    with pytest.raises(ConfigError, match="exclude each other"):
        train(SceneDataset(n=1), tmp_path / "r", _cfg(), resume=True, init="x.pt", quiet=True)
    with pytest.raises(ConfigError, match="empty"):
        train(SceneDataset(n=0), tmp_path / "r", _cfg(), quiet=True)
    with pytest.raises(ConfigError, match="device must be"):
        train(SceneDataset(n=1), tmp_path / "r", _cfg(device="tpu"), quiet=True)
    with pytest.raises(ConfigError, match="unknown gc_centre 'mode'; valid: mean, median"):
        train(SceneDataset(n=1), tmp_path / "r", _cfg(gc_centre="mode"), quiet=True)


def test_load_checkpoint_errors(tmp_path):
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "none.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="cannot be read"):
        load_checkpoint(bad)
    other = tmp_path / "other.pt"
    torch.save({"weights": 1}, other)
    with pytest.raises(CheckpointError, match="not a kitti-prep checkpoint"):
        load_checkpoint(other)
    old = tmp_path / "v1.pt"
    torch.save({"format": "kitti-prep-checkpoint", "version": 1}, old)
    with pytest.raises(CheckpointError, match=r"v1.pt has version 1, .* reads versions 2, 3, 4, 5"):
        load_checkpoint(old)


def test_version_2_checkpoints_load_with_independent_scale_heads(tmp_path):
    v2 = tmp_path / "v2.pt"
    torch.save({"format": "kitti-prep-checkpoint", "version": 2, "model": {"encoder": "resnet18"}},
               v2)
    assert load_checkpoint(v2)["model"]["coarse_to_fine"] == "none"


def test_train_init_from_weights_of_another_architecture_is_one_error(tmp_path):
    from kitti_prep.train.checkpoint import save_checkpoint

    run = train(SceneDataset(n=1), tmp_path / "a", TrainConfig(stage="depth", steps=1, batch=1,
                                                                model=TINY), quiet=True)
    state = load_checkpoint(run.checkpoint)
    key = next(iter(state["depth_net"]))
    state["depth_net"][key] = torch.zeros(1, 1, 1, 1)
    bad = save_checkpoint(tmp_path / "old.pt", {k: v for k, v in state.items()
                                                 if k not in ("format", "version")})
    with pytest.raises(CheckpointError, match=r"checkpoint .*old.pt: weights do not fit"):
        train(SceneDataset(n=1), tmp_path / "b", TrainConfig(stage="joint", steps=1, batch=1,
                                                              model=TINY), init=bad, quiet=True)


def test_init_from_a_depth_stage_keeps_the_requested_objmotion_input(tmp_path):
    depth = train(SceneDataset(n=1), tmp_path / "d", TrainConfig(stage="depth", steps=1, batch=1,
                                                                  model=TINY), quiet=True)
    full = replace(TINY, obj_input="full")
    joint = train(SceneDataset(n=1), tmp_path / "j", TrainConfig(stage="joint", steps=1, batch=1,
                                                                  model=full),
                  init=depth.checkpoint, quiet=True)
    ckpt = load_checkpoint(joint.checkpoint)
    assert ckpt["model"]["obj_input"] == "full"
    assert ckpt["objmotion_net"]["convs.0.weight"].shape[1] == 9 + 12
    # a joint checkpoint's ObjMotion-net was trained: its architecture replaces the request
    again = train(SceneDataset(n=1), tmp_path / "k", TrainConfig(stage="joint", steps=1, batch=1,
                                                                  model=TINY),
                  init=joint.checkpoint, quiet=True)
    assert load_checkpoint(again.checkpoint)["model"]["obj_input"] == "full"


@pytest.mark.parametrize("version", [2, 3])
def test_checkpoints_before_version_4_have_the_whole_image_objmotion_input(tmp_path, version):
    old = tmp_path / "old.pt"
    torch.save({"format": "kitti-prep-checkpoint", "version": version,
                "model": {"encoder": "resnet18"}}, old)
    assert load_checkpoint(old)["model"]["obj_input"] == "full"
    assert ModelConfig(**load_checkpoint(old)["model"]).obj_input == "full"


@pytest.mark.parametrize("version", [2, 3, 4])
def test_checkpoints_before_version_5_have_the_left_disparity_map_only(tmp_path, version):
    old = tmp_path / "old.pt"
    torch.save({"format": "kitti-prep-checkpoint", "version": version,
                "model": {"encoder": "resnet18"}}, old)
    assert ModelConfig(**load_checkpoint(old)["model"]).disparity_maps == 1
    assert ModelConfig().disparity_maps == 2


def test_model_config_rejects_an_unknown_objmotion_input():
    with pytest.raises(ConfigError, match="unknown obj_input 'box'; valid: crop, full"):
        replace(TINY, obj_input="box").build()


def test_checkpoint_history_keeps_every_saved_step(tmp_path):
    run = train(SceneDataset(n=2), tmp_path / "run", TrainConfig(stage="depth", steps=4, batch=1,
                                                                  save_every=2, model=TINY),
                quiet=True)
    assert sorted(p.name for p in (tmp_path / "run").glob("checkpoint*.pt")) == \
        ["checkpoint-2.pt", "checkpoint-4.pt", "checkpoint.pt"]
    assert load_checkpoint(tmp_path / "run" / "checkpoint-2.pt")["step"] == 2
    assert load_checkpoint(run.checkpoint)["step"] == 4


@pytest.mark.parametrize("step, halve_at, factor", [
    (0, (), 1.0), (99, (), 1.0), (59, (60, 80), 1.0), (60, (60, 80), 0.5),
    (79, (60, 80), 0.5), (80, (60, 80), 0.25), (99, (80, 60), 0.25),
])
def test_learning_rate_factor(step, halve_at, factor):
    assert learning_rate_factor(step, halve_at) == factor


def test_train_halves_learning_rates_on_schedule_and_on_resume(tmp_path):
    data = SceneDataset(n=2)
    cfg = _cfg(steps=4, lr_halve_at=(2,), lr_depth=1e-4, lr_objmotion=2e-4)
    straight = train(data, tmp_path / "a", cfg, quiet=True)
    rows = _rows(straight.log)
    lrs = [(float(r[rows[0].index("lr_depth")]), float(r[rows[0].index("lr_objmotion")]))
           for r in rows[1:]]
    assert lrs == [(1e-4, 2e-4), (1e-4, 2e-4), (5e-5, 1e-4), (5e-5, 1e-4)]
    train(data, tmp_path / "b", _cfg(steps=2, lr_halve_at=(2,)), quiet=True)
    resumed = train(data, tmp_path / "b", cfg, resume=True, quiet=True)
    assert _rows(resumed.log) == rows


@pytest.mark.parametrize("halve_at", [(0,), (2.5,), (3, -1)])
def test_train_rejects_halving_steps_that_are_not_steps(tmp_path, halve_at):
    with pytest.raises(ConfigError, match=r"lr_halve_at steps must be whole numbers >= 1, got"):
        train(SceneDataset(n=1), tmp_path / "r", _cfg(lr_halve_at=halve_at), quiet=True)
