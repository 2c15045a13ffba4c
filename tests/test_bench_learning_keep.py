"""``bench_learning.py --keep`` reuses data and runs only when everything that made them is unchanged.

The benchmark script lives in ``tests/bench`` (not collected); it is loaded from its file. The
synthesiser, the build and the trainer are replaced by recorders, so these tests check the reuse
decisions alone.
"""

import json
from pathlib import Path

import pytest


@pytest.fixture()
def bench(load_bench):
    return load_bench("bench_learning")


@pytest.fixture()
def fake_build(monkeypatch):
    """Replace synth.generate and builder.build; returns the list of built roots."""
    import kitti_prep.build.builder
    import kitti_prep.synth

    built = []

    def generate(split, root, **kwargs):
        Path(root).mkdir(parents=True, exist_ok=True)

    def build(config, root, shards, masks=None, workers=1):
        Path(shards).mkdir(parents=True, exist_ok=True)
        (Path(shards) / "manifest.json").write_text("{}")
        built.append(Path(root).name)

    monkeypatch.setattr(kitti_prep.synth, "generate", generate)
    monkeypatch.setattr(kitti_prep.build.builder, "build", build)
    return built


@pytest.fixture()
def fake_train(monkeypatch):
    """Replace the trainer by a recorder; returns the list of (run name, init bytes, lr_depth)."""
    pytest.importorskip("torch")
    import kitti_prep.train

    trained = []

    def train(data, run, tc, init=None, quiet=False):
        Path(run).mkdir(parents=True, exist_ok=True)
        (Path(run) / f"checkpoint-{tc.steps}.pt").write_bytes(b"ckpt")
        trained.append((Path(run).name, None if init is None else Path(init).read_bytes(),
                        tc.lr_depth))

    monkeypatch.setattr(kitti_prep.train, "train", train)
    monkeypatch.setattr(kitti_prep.train, "TripletDataset", lambda *a, **k: None)
    return trained


def test_record_then_recorded_round_trip(bench, tmp_path):
    stamp = tmp_path / "x.json"
    assert not bench.recorded(stamp, {"a": 1})  # no record yet
    bench.record(stamp, {"a": 1, "b": [96, 320]})
    assert bench.recorded(stamp, {"b": [96, 320], "a": 1})
    assert bench.recorded(stamp, {"b": (96, 320), "a": 1})  # as JSON writes it
    assert not bench.recorded(stamp, {"a": 2, "b": [96, 320]})
    stamp.write_text("{not json")
    assert not bench.recorded(stamp, {"a": 1, "b": [96, 320]})


def test_keep_reuses_data_only_for_the_same_configuration(bench, fake_build, tmp_path):
    cfg = dict(bench.CONFIGS["smoke"])
    bench.make_data(tmp_path, cfg, keep=True)
    assert fake_build == ["raw_tree", "flow_tree", "tracking_tree"]
    bench.make_data(tmp_path, cfg, keep=True)
    assert fake_build == ["raw_tree", "flow_tree", "tracking_tree"]  # all reused
    cfg["raw"] = (cfg["raw"][0] + 1, cfg["raw"][1])
    bench.make_data(tmp_path, cfg, keep=True, overwrite=True)
    assert fake_build[3:] == ["raw_tree"]  # only the changed split is rebuilt
    bench.make_data(tmp_path, cfg, keep=False, overwrite=True)
    assert fake_build[4:] == ["raw_tree", "flow_tree", "tracking_tree"]


def test_keep_does_not_reuse_data_without_a_record(bench, fake_build, tmp_path):
    cfg = dict(bench.CONFIGS["smoke"])
    bench.make_data(tmp_path, cfg, keep=True)
    (tmp_path / "flow_bench_inputs.json").unlink()  # e.g. data of an older script
    bench.make_data(tmp_path, cfg, keep=True, overwrite=True)
    assert fake_build[3:] == ["flow_tree"]


@pytest.mark.train
def test_keep_retrains_a_run_whose_initial_checkpoint_changed(bench, fake_build, fake_train,
                                                              tmp_path):
    cfg = dict(bench.CONFIGS["smoke"])
    paths = bench.make_data(tmp_path, cfg, keep=True)
    init = tmp_path / "init.pt"
    init.write_bytes(b"depth A")
    bench.run_stage(tmp_path, "joint", paths, cfg, "joint", 4, init, True, "cpu")
    bench.run_stage(tmp_path, "joint", paths, cfg, "joint", 4, init, True, "cpu")
    trained = [t[:2] for t in fake_train]
    assert trained == [("joint", b"depth A")]  # reused: same inputs
    init.write_bytes(b"depth B")  # the depth stage was retrained
    bench.run_stage(tmp_path, "joint", paths, cfg, "joint", 4, init, True, "cpu")
    bench.run_stage(tmp_path, "joint", paths, cfg, "joint", 4, init, True, "cpu",
                    lambda_gc=0.0)
    trained = [t[:2] for t in fake_train]
    assert trained[1:] == [("joint", b"depth B"), ("joint", b"depth B")]
    record = json.loads((tmp_path / "joint" / bench.INPUTS_FILE).read_text())
    assert record["overrides"] == {"lambda_gc": 0.0}


@pytest.mark.train
def test_keep_retrains_when_the_trainer_or_its_defaults_changed(bench, fake_build, fake_train,
                                                                tmp_path, monkeypatch):
    import functools

    import kitti_prep.train

    cfg = dict(bench.CONFIGS["smoke"])
    paths = bench.make_data(tmp_path, cfg, keep=True)
    bench.run_stage(tmp_path, "depth", paths, cfg, "depth", 4, None, True, "cpu")
    bench.run_stage(tmp_path, "depth", paths, cfg, "depth", 4, None, True, "cpu")
    trained = lambda: [t[2] for t in fake_train]  # noqa: E731
    assert trained() == [1e-4]
    monkeypatch.setattr(kitti_prep.train, "TrainConfig",
                        functools.partial(kitti_prep.train.TrainConfig, lr_depth=3e-4))
    bench.run_stage(tmp_path, "depth", paths, cfg, "depth", 4, None, True, "cpu")
    assert trained() == [1e-4, 3e-4]  # a changed default is a changed run
    real = bench.source_sha256
    monkeypatch.setattr(bench, "source_sha256",
                        lambda trainer: "edited" if trainer else real(trainer))
    bench.run_stage(tmp_path, "depth", paths, cfg, "depth", 4, None, True, "cpu")
    assert trained() == [1e-4, 3e-4, 3e-4]  # an edited trainer is a changed run
    assert len(fake_build) == 3  # the data outlived both


def test_data_record_names_the_sources_that_made_it(bench, fake_build, tmp_path, monkeypatch):
    cfg = dict(bench.CONFIGS["smoke"])
    bench.make_data(tmp_path, cfg, keep=True)
    monkeypatch.setattr(bench, "source_sha256", lambda trainer: "synth edited")
    bench.make_data(tmp_path, cfg, keep=True, overwrite=True)
    assert fake_build[3:] == ["raw_tree", "flow_tree", "tracking_tree"]


def test_source_hashes_split_the_trainer_from_the_rest(bench):
    trainer, rest = bench.source_sha256(trainer=True), bench.source_sha256(trainer=False)
    assert trainer != rest and len(trainer) == len(rest) == 64
    assert bench.source_sha256(trainer=True) == trainer  # deterministic


@pytest.mark.parametrize("factor, abs_rel", [(1.0, 0.0), (0.5, 0.5), (0.75, 0.25)])  # no clip at 80 m
def test_depth_by_range_against_the_exact_depth(bench, tmp_path, factor, abs_rel):
    import h5py
    import numpy as np

    from kitti_prep.synth import generate
    from kitti_prep.synth.groundtruth import SequenceGT

    generate("flow2015", tmp_path, sequences=1, frames=3, size=(48, 160), sensor_noise=False)
    gt = SequenceGT(tmp_path / "synth_gt" / "flow2015" / "000000")
    frame = gt.frames[1]
    depth = gt.depth(frame)
    pred = np.where(np.isfinite(depth), depth * factor, 80.0).astype(np.float32)
    with h5py.File(tmp_path / "preds.h5", "w") as f:
        f["key"] = np.array([f"000000/{frame:010d}".encode()])
        f["depth"] = pred[None]
    parts = bench.depth_by_range(tmp_path / "preds.h5", tmp_path)
    used = {k: v for k, v in parts.items() if v["pixels"]}
    assert any(k.startswith("objects") for k in used) and any(k.startswith("rest") for k in used)
    assert sum(v["share"] for v in parts.values()) == pytest.approx(1.0, abs=1e-3)
    for v in used.values():
        assert v["abs_rel"] == pytest.approx(abs_rel, abs=1e-4)
    assert sum(v["abs_rel_part"] for v in parts.values()) == pytest.approx(abs_rel, abs=1e-3)


def test_data_hash_follows_what_makes_the_data(bench, tmp_path, monkeypatch):
    for rel in ("train/loop.py", "train/predict.py", "commands/train.py", "synth/render.py",
                "builder.py"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text("x = 1\n")
    monkeypatch.setattr(bench, "PACKAGE", tmp_path)
    data, trainer = bench.source_sha256(trainer=False), bench.source_sha256(trainer=True)
    (tmp_path / "commands/train.py").write_text("x = 2\n")  # the command line
    assert bench.source_sha256(trainer=False) == data
    assert bench.source_sha256(trainer=True) == trainer
    (tmp_path / "train/predict.py").write_text("x = 2\n")  # inference: preds are remade
    assert bench.source_sha256(trainer=False) == data
    assert bench.source_sha256(trainer=True) == trainer
    (tmp_path / "train/loop.py").write_text("x = 2\n")  # the trainer
    assert bench.source_sha256(trainer=False) == data
    assert bench.source_sha256(trainer=True) != trainer
    (tmp_path / "synth/render.py").write_text("x = 2\n")  # the synthesiser
    assert bench.source_sha256(trainer=False) != data


@pytest.mark.train
def test_keep_shares_the_depth_stage_between_objmotion_inputs(bench, fake_build, fake_train,
                                                              tmp_path):
    cfg = dict(bench.CONFIGS["smoke"])
    paths = bench.make_data(tmp_path, cfg, keep=True)
    init = tmp_path / "init.pt"
    init.write_bytes(b"depth A")
    bench.run_stage(tmp_path, "depth", paths, cfg, "depth", 4, None, True, "cpu")
    bench.run_stage(tmp_path, "joint", paths, cfg, "joint", 4, init, True, "cpu")
    full = dict(cfg, obj_input="full")
    bench.run_stage(tmp_path, "depth", paths, full, "depth", 4, None, True, "cpu")
    bench.run_stage(tmp_path, "joint", paths, full, "joint", 4, init, True, "cpu")
    assert [t[0] for t in fake_train] == ["depth", "joint", "joint"]  # depth reused
    record = json.loads((tmp_path / "joint" / bench.INPUTS_FILE).read_text())
    assert record["train_config"]["model"]["obj_input"] == "full"
    depth = json.loads((tmp_path / "depth" / bench.INPUTS_FILE).read_text())
    assert depth["train_config"]["model"]["obj_input"] == "crop"


def test_data_of_other_inputs_is_refused_not_deleted(bench, fake_build, tmp_path, capsys):
    smoke, cpu = dict(bench.CONFIGS["smoke"]), dict(bench.CONFIGS["cpu"])
    bench.make_data(tmp_path, smoke, keep=True)
    with pytest.raises(SystemExit, match=(
            rf"bench: {tmp_path / 'raw_tree'} and {tmp_path / 'raw_shards'} already exist "
            rf"\(made from other inputs: frames {smoke['raw'][1]} there, {cpu['raw'][1]} now, "
            r".*\); not deleting them: pass the --config that made them with --keep to reuse "
            r"them, --overwrite to replace them, or another --work")):
        bench.make_data(tmp_path, cpu, keep=True)
    with pytest.raises(SystemExit, match=r"already exist \(--keep not given\)"):
        bench.make_data(tmp_path, smoke, keep=False)
    assert (tmp_path / "raw_shards" / "manifest.json").is_file() and len(fake_build) == 3
    bench.make_data(tmp_path, cpu, keep=True, overwrite=True)
    assert f"bench: replacing {tmp_path / 'raw_tree'} and {tmp_path / 'raw_shards'} (made from " \
        "other inputs" in capsys.readouterr().err
    assert fake_build[3:] == ["raw_tree", "flow_tree", "tracking_tree"]


@pytest.mark.train
def test_objmotion_oracle_on_another_configs_data_refuses_before_any_work(load_bench, fake_build,
                                                                          tmp_path):
    load_bench("bench_learning").make_data(tmp_path, dict(load_bench("bench_learning").CONFIGS[
        "smoke"]), keep=True)
    oracle = load_bench("bench_objmotion_oracle")
    with pytest.raises(SystemExit, match=rf"bench: {tmp_path / 'raw_tree'} and .* already exist "
                                         r"\(made from other inputs: .*\); not deleting them"):
        oracle.main(["--work", str(tmp_path), "--checkpoint", str(tmp_path / "none.pt"),
                     "--threads", "1"])
    assert (tmp_path / "raw_shards" / "manifest.json").is_file() and len(fake_build) == 3


def test_near_objects_and_eigen_style_are_perfect_for_the_exact_depth_and_off_for_a_scaled_one(
        bench, tmp_path):
    import h5py
    import numpy as np

    from kitti_prep.synth import generate
    from kitti_prep.synth.groundtruth import SequenceGT

    root = tmp_path / "flow"
    generate("flow2015", root, sequences=1, frames=3, size=(96, 320), testing=0,
             sensor_noise=False)
    gt = SequenceGT(root / "synth_gt" / "flow2015" / "000000")
    depth, (disp, _) = gt.depth(10), gt.disparity(10)
    assert ((gt.object_ids(10) > 0) & (depth < 10)).any()  # the scene has near objects

    def preds(scale: float):
        path = tmp_path / f"preds-{scale}.h5"
        with h5py.File(path, "w") as f:
            f["key"] = np.array([b"000000/10"])
            f["depth"] = np.where(np.isfinite(depth), depth * scale, 1000.0)[None]
            f["disp"] = (disp / scale)[None]
        return path

    exact = bench.near_objects(preds(1.0), root)
    assert exact["pixels"] > 0 and exact["D1"] == 0.0 and exact["abs_rel"] == 0.0
    eigen = bench.eigen_style(preds(1.0), root)
    assert eigen["abs_rel"] == 0.0 and eigen["a1"] == 1.0 and eigen["images"] == 1
    off = bench.near_objects(preds(1.25), root)
    assert off["abs_rel"] == pytest.approx(0.25, abs=1e-4) and off["D1"] > 0
    # 25 % everywhere but where the scaled prediction passes the 80 m cap
    assert 0.24 < bench.eigen_style(preds(1.25), root)["abs_rel"] <= 0.25


def test_box_summary_reports_parked_objects_apart(bench):
    rows = [{"bev_iou": 0.5, "iou_3d": 0.4, "static_bev_iou": 0.6, "static_iou_3d": 0.5,
             "own_motion_m": 1.0},
            {"bev_iou": 0.9, "iou_3d": 0.8, "static_bev_iou": 1.0, "static_iou_3d": 0.9,
             "own_motion_m": 0.0}]
    s = bench.box_summary(rows)
    assert (s["moving_objects"], s["parked_objects"]) == (1, 1)
    assert (s["parked_bev_iou"], s["parked_ego_bev_iou"], s["moving_bev_iou"]) == (0.9, 1.0, 0.5)


def test_data_seeds_give_every_split_its_own_seed(bench):
    cfg = dict(bench.CONFIGS["smoke"])
    seeds = {n: bench.split_seed(n, cfg) for n in bench.SEED_OFFSETS}
    assert seeds == {"raw": 0, "flow": 1, "tracking": 2, "multiview": 3}
    cfg["data_seed"] = 1
    assert {n: bench.split_seed(n, cfg) for n in bench.SEED_OFFSETS} == {
        "raw": 4, "flow": 5, "tracking": 6, "multiview": 7}
    assert bench.data_inputs("multiview", cfg)["split"] == "flow2015_multiview"
