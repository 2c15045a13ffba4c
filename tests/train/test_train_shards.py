"""End to end on tiny synthetic shards: the torch Dataset, `kitti-prep train` and `predict`."""

import csv
import json

import h5py
import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from kitti_prep.cli import main
from kitti_prep.errors import ConfigError
from kitti_prep.geometry import invert, resize_labels
from kitti_prep.shards import ShardDataset
from kitti_prep.train import PRED_DATASETS, TripletDataset

NATIVE = (96, 320)
SIZE = (64, 192)


@pytest.fixture(scope="session")
def shards(tmp_path_factory):
    """Two synthetic scene flow 2015 scenes with clean masks, built at 64x192."""
    from kitti_prep.build.builder import build
    from kitti_prep.stages.pipeline_config import load_pipeline
    from kitti_prep.synth import generate

    root = tmp_path_factory.mktemp("synth")
    generate("flow2015", root, sequences=2, frames=3, size=NATIVE, sensor_noise=False)
    out = tmp_path_factory.mktemp("shards")
    config = load_pipeline("flow2015").with_stage_params("resize", size=list(SIZE))
    build(config, root, out, masks=root / "masks_clean.json")
    return out


def test_triplet_dataset_returns_documented_tensors(shards):
    ds = TripletDataset(shards, color_aug=False)
    assert len(ds) == 2 and len(TripletDataset(shards, subset="train")) == 0
    s = ds[0]
    ref = ShardDataset(shards)[0]
    assert s["left"].shape == (3, *SIZE, 3) and s["left"].dtype == torch.uint8
    assert torch.equal(s["left"], torch.from_numpy(ref["left"]))
    assert s["K"].dtype == torch.float32 and s["T_src_tgt"].shape == (2, 4, 4)
    assert s["instances"].shape == (3, *SIZE) and s["instance_class"].shape == (16,)
    assert s["instance_class"][: len(ref["instance_class"])].tolist() == \
        ref["instance_class"].astype(int).tolist()
    assert s["color"].tolist() == [1.0, 1.0, 1.0, 0.0] and not bool(s["flipped"])
    assert s["depth_frame"].dtype == torch.int64
    drawn = {int(ds[(0, seed)]["depth_frame"]) for seed in range(30)}
    assert drawn == {0, 1, 2}  # every frame of the triplet is a depth-stage image


def test_triplet_dataset_limits_instances(shards):
    ds = TripletDataset(shards, max_instances=1, color_aug=False)
    s = ds[0]
    assert s["instance_class"].shape == (1,) and int(s["instances"].max()) <= 1


def test_triplet_dataset_flip_is_seeded_per_item(shards):
    ds = TripletDataset(shards, flip="mirror", flip_prob=1.0)
    a, b = ds[(0, 5)], ds[(0, 5)]
    assert bool(a["flipped"]) and torch.equal(a["color"], b["color"])
    assert float(a["baseline"]) < 0
    assert not torch.equal(ds[(0, 6)]["color"], a["color"])
    with pytest.raises(ConfigError, match="unknown flip mode"):
        TripletDataset(shards, flip="vertical")


def test_triplet_dataset_same_batches_with_workers(shards):
    ds = TripletDataset(shards, flip="swap")
    items = [(0, 1), (1, 2), (0, 3), (1, 4)]
    plain = list(DataLoader(ds, batch_size=2, sampler=items, num_workers=0))
    multi = list(DataLoader(ds, batch_size=2, sampler=items, num_workers=2))
    for a, b in zip(plain, multi, strict=True):
        assert list(b) == list(a) and b["key"] == a["key"]  # the images came through a shared region
        for k in a:
            if k != "key":
                assert b[k].dtype == a[k].dtype and b[k].shape == a[k].shape, k
                assert torch.equal(a[k], b[k]), k


def _batches(ds, **loader):
    return list(DataLoader(ds, batch_size=2, **loader))


def _same(a, b, keys=("left", "K", "T_src_tgt", "color", "flipped", "instances")):
    return all(torch.equal(a[k], b[k]) for k in keys)


def test_triplet_dataset_set_epoch_gives_fresh_augmentation(shards):
    ds = TripletDataset(shards, flip="mirror", crop=(32, 96))
    first = ds[0]
    ds.set_epoch(1)
    second = ds[0]
    assert ds.epoch == 1 and not torch.equal(first["color"], second["color"])
    again = TripletDataset(shards, flip="mirror", crop=(32, 96))
    assert _same(again[0], first)  # (seed, epoch 0, index 0) again
    again.set_epoch(1)
    assert _same(again[0], second)


def test_triplet_dataset_set_epoch_leaves_step_sampler_items_alone(shards):
    ds = TripletDataset(shards, flip="mirror")
    before = ds[(1, 7)]
    ds.set_epoch(3)
    assert _same(ds[(1, 7)], before)
    with pytest.raises(ConfigError, match="epoch must be >= 0"):
        ds.set_epoch(-1)


@pytest.mark.parametrize("persistent", [False, True])
def test_triplet_dataset_epochs_reach_dataloader_workers(shards, persistent):
    """The README recipe: a plain DataLoader, set_epoch before each epoch, 2 workers."""
    ds = TripletDataset(shards, flip="mirror")
    reference = []
    for epoch in (0, 1):
        ds.set_epoch(epoch)
        reference.append(_batches(ds))
    ds.set_epoch(0)
    loader = DataLoader(ds, batch_size=2, num_workers=2, persistent_workers=persistent)
    for epoch in (0, 1):
        ds.set_epoch(epoch)
        for a, b in zip(reference[epoch], list(loader), strict=True):
            assert _same(a, b)
    assert not torch.equal(reference[0][0]["color"], reference[1][0]["color"])


def _train(shards, out, stage, steps, *extra):
    return main(["train", "--shards", str(shards), "--stage", stage, "--steps", str(steps),
                 "--out", str(out), "--encoder", "resnet18", "--base-width", "4", "--subset", "all",
                 "--batch", "1", "-q", *extra])


@pytest.fixture(scope="session")
def trained(shards, tmp_path_factory):
    runs = tmp_path_factory.mktemp("runs")
    assert _train(shards, runs / "depth", "depth", 2) == 0
    assert _train(shards, runs / "joint", "joint", 1, "--init",
                  str(runs / "depth" / "checkpoint.pt")) == 0
    assert _train(shards, runs / "obj", "objmotion", 1, "--init",
                  str(runs / "joint" / "checkpoint.pt")) == 0
    return runs


def test_cli_train_all_three_stages_and_resume(shards, trained, capsys):
    for stage in ("depth", "joint", "obj"):
        assert (trained / stage / "checkpoint.pt").is_file()
        assert (trained / stage / "log.csv").read_text().count("\n") >= 2
    assert _train(shards, trained / "depth", "depth", 3, "--resume") == 0
    assert "to step 3" in capsys.readouterr().out


def test_cli_train_lr_halve_at_reaches_the_run(shards, tmp_path):
    assert _train(shards, tmp_path / "r", "depth", 2, "--lr-depth", "1e-3",
                  "--lr-halve-at", "1") == 0
    config = json.loads((tmp_path / "r" / "config.json").read_text())
    assert config["train"]["lr_halve_at"] == [1]
    with open(tmp_path / "r" / "log.csv", newline="") as fh:
        assert [float(r["lr_depth"]) for r in csv.DictReader(fh)] == [1e-3, 5e-4]


def test_cli_train_gc_centre_reaches_the_run(shards, trained, tmp_path):
    assert _train(shards, tmp_path / "r", "joint", 1, "--gc-centre", "mean", "--init",
                  str(trained / "depth" / "checkpoint.pt")) == 0
    config = json.loads((tmp_path / "r" / "config.json").read_text())
    assert config["train"]["gc_centre"] == "mean"
    with open(tmp_path / "r" / "log.csv", newline="") as fh:
        assert float(next(csv.DictReader(fh))["L_gc"]) >= 0.0


def test_cli_train_obj_input_reaches_the_checkpoint_and_predict(shards, trained, tmp_path):
    assert _train(shards, tmp_path / "r", "joint", 1, "--obj-input", "full", "--init",
                  str(trained / "depth" / "checkpoint.pt")) == 0
    ckpt = torch.load(tmp_path / "r" / "checkpoint.pt", weights_only=True)
    assert ckpt["model"]["obj_input"] == "full"
    assert torch.load(trained / "joint" / "checkpoint.pt",
                      weights_only=True)["model"]["obj_input"] == "crop"
    out = tmp_path / "preds.h5"
    assert main(["predict", "--checkpoint", str(tmp_path / "r" / "checkpoint.pt"),
                 "--shards", str(shards), "--out", str(out), "-q"]) == 0
    with h5py.File(out, "r") as f:
        assert (f["instance_class"][:] > 0).any()


def test_cli_train_lambda_hint_reaches_the_checkpoint_and_the_log(shards, tmp_path):
    assert _train(shards, tmp_path / "r", "depth", 1, "--lambda-hint", "0") == 0
    ckpt = torch.load(tmp_path / "r" / "checkpoint.pt", weights_only=True)
    assert ckpt["train"]["lambda_hint"] == 0.0
    with open(tmp_path / "r" / "log.csv", newline="") as fh:
        assert next(csv.DictReader(fh))["L_hint"] == ""
    assert _train(shards, tmp_path / "h", "depth", 1) == 0
    with open(tmp_path / "h" / "log.csv", newline="") as fh:
        assert float(next(csv.DictReader(fh))["L_hint"]) > 0


def test_cli_train_disparity_maps_reaches_the_checkpoint_and_predict(shards, tmp_path):
    assert _train(shards, tmp_path / "r", "depth", 1, "--disparity-maps", "1") == 0
    ckpt = torch.load(tmp_path / "r" / "checkpoint.pt", weights_only=True)
    assert ckpt["model"]["disparity_maps"] == 1
    assert ckpt["depth_net"]["heads.0.1.weight"].shape[0] == 1
    with open(tmp_path / "r" / "log.csv", newline="") as fh:
        assert next(csv.DictReader(fh))["L_lr"] == ""
    out = tmp_path / "preds.h5"
    assert main(["predict", "--checkpoint", str(tmp_path / "r" / "checkpoint.pt"),
                 "--shards", str(shards), "--out", str(out), "-q"]) == 0
    with h5py.File(out, "r") as f:
        assert np.isfinite(f["depth"][:]).all()


def test_cli_train_errors_are_one_line(shards, tmp_path, capsys):
    code = main(["train", "--shards", str(shards), "--stage", "depth", "--steps", "1",
                 "--out", str(tmp_path / "r"), "-q"])
    err = capsys.readouterr().err
    assert code == 2 and "no triplets" in err and "subset 'train'" in err and "\n" == err[-1]
    assert err.count("\n") == 1
    code = main(["predict", "--checkpoint", str(tmp_path / "none.pt"), "--shards", str(shards),
                 "--out", str(tmp_path / "p.h5"), "-q"])
    assert code == 2 and "does not exist" in capsys.readouterr().err


def test_cli_predict_writes_documented_datasets(shards, trained, tmp_path):
    out = tmp_path / "preds.h5"
    assert main(["predict", "--checkpoint", str(trained / "obj" / "checkpoint.pt"),
                 "--shards", str(shards), "--out", str(out), "-q"]) == 0
    ref = ShardDataset(shards)
    with h5py.File(out, "r") as f:
        assert set(f) == set(PRED_DATASETS)
        n = len(ref)
        m = ref[0]["instance_class"].shape[0]
        assert f["key"].asstr()[:].tolist() == ref.keys()
        assert f["size"][:].tolist() == [list(NATIVE)] * n
        assert f["disp"].shape == (n, *NATIVE) and f["disp"].dtype == np.float32
        assert f["instances"].dtype == np.uint8 and f["instance_class"].shape == (n, m)
        assert f["pseudo_motion"].shape == (n, m, 2, 4, 4)
        assert f.attrs["size_source"] == "native"
        for i in range(n):
            s = ref[i]
            assert np.allclose(f["K"][i], s["K_native"])
            fx_b = s["K_native"][0, 0] * s["baseline"]
            assert np.allclose(f["disp"][i] * f["depth"][i], fx_b, rtol=1e-4)
            assert np.array_equal(f["instances"][i], resize_labels(s["instances"][1], NATIVE))
            assert np.allclose(f["T_src_tgt"][i], s["T_src_tgt"])
            cls = f["instance_class"][i]
            P, O = f["pseudo_motion"][i], f["obj_motion"][i]
            for j in range(m):
                if cls[j] == 0:
                    assert np.array_equal(P[j], np.tile(np.eye(4), (2, 1, 1)))
                    assert np.array_equal(O[j], P[j])
                else:
                    assert cls[j] == s["instance_class"][j]
                    for k in range(2):
                        assert np.allclose(O[j, k], invert(s["T_src_tgt"][k]) @ P[j, k], atol=1e-5)
            assert (cls > 0).sum() >= 1


@pytest.mark.parametrize("command", ["train", "predict"])
def test_cli_without_torch_says_how_to_install(command, monkeypatch):
    import argparse
    import importlib
    import sys

    module = importlib.import_module(f"kitti_prep.commands.{command}")
    monkeypatch.setitem(sys.modules, "torch", None)  # import torch now raises ImportError
    from kitti_prep.errors import TorchMissingError

    with pytest.raises(TorchMissingError, match=r"pip install 'kitti-prep\[train\]'"):
        module.run(argparse.Namespace())


def test_predict_sample_without_native_size_uses_the_shard_size():
    from kitti_prep.train import ModelConfig
    from kitti_prep.train.predict import predict_sample
    from .train_scene import numpy_sample

    s, _ = numpy_sample(size=(64, 128))
    depth_net, obj_net = ModelConfig("resnet18", base_width=4, obj_width=4).build()
    row = predict_sample(s, depth_net.eval(), obj_net.eval(), m=3)
    assert not row["native"] and row["size"].tolist() == [64, 128]
    assert np.allclose(row["K"], s["K"])
    assert np.allclose(row["disp"] * row["depth"], s["K"][0, 0] * s["baseline"], rtol=1e-4)
    assert row["instance_class"].tolist() == [3, 0, 0] and row["n_instances"] == 1
    assert row["pseudo_motion"].shape == (3, 2, 4, 4)


def _ramp(h=4, w=40):
    return torch.linspace(0.01, 0.2, w).expand(1, 1, h, w).clone()


def test_flip_average_takes_each_border_from_the_prediction_that_sees_it():
    from kitti_prep.train.predict import FLIP_BORDER, flip_average

    disp, mirror = _ramp(), 0.1 * torch.ones(1, 1, 4, 40)
    out = flip_average(disp, mirror)
    band = int(FLIP_BORDER * 39)  # columns whose x = c / 39 is inside the border band
    assert torch.allclose(out[..., :band + 1], mirror[..., :band + 1])  # left: the mirrored one
    assert torch.allclose(out[..., -band - 1:], disp[..., -band - 1:])  # right: the image's own
    middle = slice(2 * band + 2, 40 - 2 * band - 2)  # past both ramps: the mean
    assert torch.allclose(out[..., middle], 0.5 * (disp + mirror)[..., middle])
    assert (out >= torch.minimum(disp, mirror) - 1e-7).all()
    assert (out <= torch.maximum(disp, mirror) + 1e-7).all()


def test_flip_average_keeps_a_map_that_its_mirror_reproduces():
    from kitti_prep.train.predict import flip_average

    disp = torch.rand(2, 1, 5, 33)
    assert torch.allclose(flip_average(disp, disp.flip(-1)), disp)


def test_flip_average_refuses_mismatched_shapes():
    from kitti_prep.train.predict import flip_average

    with pytest.raises(ValueError, match=r"disp and disp_of_mirror .* \(1, 1, 4, 40\) and "
                                         r"\(1, 1, 4, 39\)"):
        flip_average(_ramp(), _ramp(w=39))


def test_predict_sample_post_process_blends_with_the_mirrored_image():
    from kitti_prep.train import ModelConfig
    from kitti_prep.train.predict import flip_average, predict_sample
    from .train_scene import numpy_sample

    s, _ = numpy_sample(size=(64, 128))
    depth_net, obj_net = ModelConfig("resnet18", base_width=4, obj_width=4).build()
    depth_net, obj_net = depth_net.eval(), obj_net.eval()
    plain = predict_sample(s, depth_net, obj_net, m=3)
    post = predict_sample(s, depth_net, obj_net, m=3, post_process=True)
    image = torch.from_numpy(np.ascontiguousarray(s["left"][1])).permute(2, 0, 1)[None] / 255.0
    with torch.no_grad():
        want = flip_average(depth_net(image)[0], depth_net(image.flip(-1))[0])
    fx_b = float(s["K"][0][0]) * abs(float(s["baseline"]))
    assert np.allclose(post["disp"], want[0, 0].numpy() * 128, rtol=1e-4, atol=1e-4)
    assert np.allclose(post["disp"] * post["depth"], fx_b, rtol=1e-4)
    assert not np.allclose(post["disp"], plain["disp"])  # the random net is not mirror-symmetric
    assert np.array_equal(post["pseudo_motion"], plain["pseudo_motion"])


def test_cli_predict_post_process_is_recorded(shards, trained, tmp_path):
    out = tmp_path / "preds.h5"
    assert main(["predict", "--checkpoint", str(trained / "obj" / "checkpoint.pt"),
                 "--shards", str(shards), "--out", str(out), "--post-process", "-q"]) == 0
    with h5py.File(out, "r") as f:
        assert bool(f.attrs["post_process"]) is True


def test_cli_train_ema_decay_reaches_the_checkpoint(shards, tmp_path):
    assert _train(shards, tmp_path / "r", "depth", 2, "--ema-decay", "0.5") == 0
    config = json.loads((tmp_path / "r" / "config.json").read_text())
    assert config["train"]["ema_decay"] == 0.5
    ckpt = torch.load(tmp_path / "r" / "checkpoint.pt", weights_only=True)
    assert ckpt["ema"]["decay"] == 0.5 and ckpt["ema"]["updates"] == 2


@pytest.mark.parametrize("option, value, held", [("--base-width", "8", "4"),
                                                 ("--encoder", "resnet50", "resnet18")])
def test_cli_train_refuses_an_architecture_the_checkpoint_contradicts(shards, trained, tmp_path,
                                                                      capsys, option, value, held):
    depth = trained / "depth" / "checkpoint.pt"
    assert _train(shards, tmp_path / "r", "joint", 1, option, value, "--init", str(depth)) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"kitti-prep: error: {option} {value} contradicts --init {depth}, whose "
                   f"networks have {option} {held}; drop {option} (a checkpoint keeps its "
                   "architecture) or train without the checkpoint")
    assert not (tmp_path / "r").exists()
    assert _train(shards, trained / "depth", "depth", 3, "--resume", option, value) == 2
    assert f"{option} {value} contradicts --resume {trained / 'depth' / 'checkpoint.pt'}" in \
        capsys.readouterr().err


def test_cli_train_init_without_architecture_options_takes_the_checkpoints(shards, trained,
                                                                           tmp_path):
    assert main(["train", "--shards", str(shards), "--stage", "joint", "--steps", "1", "--out",
                 str(tmp_path / "r"), "--subset", "all", "--batch", "1", "-q", "--init",
                 str(trained / "depth" / "checkpoint.pt")]) == 0
    model = torch.load(tmp_path / "r" / "checkpoint.pt", weights_only=True)["model"]
    assert (model["encoder"], model["base_width"]) == ("resnet18", 4)
