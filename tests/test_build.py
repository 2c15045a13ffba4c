"""End-to-end builds on small fake trees: layouts, gaps, bad inputs, resume, lock, workers."""

from __future__ import annotations

import fcntl
import os

import numpy as np
import pytest

from .fake_kitti import make_flow2015_tree, make_odometry_tree, odometry_poses
from kitti_prep.build.builder import build
from kitti_prep.build.planning import plan_tasks
from kitti_prep.build.subsets import assign_subset
from kitti_prep.stages.pipeline_config import load_pipeline
from kitti_prep.errors import ConfigError, DataLayoutError, OutputLockedError
from kitti_prep.geometry import invert, scale_intrinsics
from kitti_prep.io.images import read_rgb
from kitti_prep.sample import FrameSpec, SequenceSpec, StereoCalib
from kitti_prep.shards import Manifest, ShardDataset, verify


def _cfg(split, source="none", **shards):
    cfg = load_pipeline(split).with_stage_params("egomotion", source=source)
    cfg.shards.update(shards)
    return cfg


@pytest.fixture
def flow_tree(tmp_path):
    return make_flow2015_tree(tmp_path / "sf", scenes=3)


def test_build_flow2015_writes_one_triplet_per_scene_with_native_gt(flow_tree, tmp_path):
    report = build(_cfg("flow2015"), flow_tree, tmp_path / "out")
    assert (report.n_triplets, report.n_frames, report.skipped_frames) == (3, 9, 0)
    with ShardDataset(tmp_path / "out") as ds:
        sample = ds["000001/0000000010"]
        assert sample["left"].shape == (3, 192, 640, 3) and sample["left"].dtype == np.uint8
        assert sample["gt"]["disp_occ_0"].shape == (40, 120)
        np.testing.assert_allclose(sample["size_native"], (40, 120))
        # the stored K is the native K rescaled by the pixel-centre rule
        K_native = sample["K_native"]
        np.testing.assert_allclose(sample["K"], scale_intrinsics(K_native, (40, 120), (192, 640)),
                                   rtol=1e-6)
        assert sample["baseline"] == pytest.approx(0.54, abs=1e-6)
    manifest = Manifest.read(tmp_path / "out")
    assert set(manifest.assignment.values()) == {"val"}  # flow2015 is the evaluation set


def test_build_stores_frames_decoded_resized_with_area_filter(flow_tree, tmp_path):
    build(_cfg("flow2015"), flow_tree, tmp_path / "out")
    import cv2

    raw = read_rgb(flow_tree / "data_scene_flow" / "training" / "image_2" / "000000_10.png")
    with ShardDataset(tmp_path / "out") as ds:
        np.testing.assert_array_equal(ds[0]["left"][1],
                                      cv2.resize(raw, (640, 192), interpolation=cv2.INTER_AREA))


def test_build_odometry_gt_egomotion_matches_poses(tmp_path):
    root = make_odometry_tree(tmp_path / "odo", frames=6)
    build(_cfg("odometry", "gt"), root, tmp_path / "out")
    poses = odometry_poses(6)
    with ShardDataset(tmp_path / "out") as ds:
        assert len(ds) == 4
        s = ds["00/0000000002"]
        np.testing.assert_allclose(s["T_src_tgt"][0], invert(poses[1]) @ poses[2], atol=1e-5)
        np.testing.assert_allclose(s["T_src_tgt"][1], invert(poses[3]) @ poses[2], atol=1e-5)
        assert s["vo_ok"].all()
        # grey odometry images are stored as three equal channels
        assert (s["left"][..., 0] == s["left"][..., 2]).all()


def test_build_triplets_never_span_a_missing_frame(tmp_path):
    root = make_odometry_tree(tmp_path / "odo", frames=8, skip=(4,))
    build(_cfg("odometry", "gt"), root, tmp_path / "out")
    with ShardDataset(tmp_path / "out") as ds:
        centres = sorted(int(k.split("/")[1]) for k in (ds[i]["key"] for i in range(len(ds))))
    assert centres == [1, 2, 6]
    skipped = {t["key"]: t["reason"] for t in Manifest.read(tmp_path / "out").skipped_triplets}
    assert skipped == {"00/0000000003": "frame 00/0000000004 is missing",
                       "00/0000000005": "frame 00/0000000004 is missing"}


def test_build_records_corrupt_frame_and_goes_on(flow_tree, tmp_path):
    bad = flow_tree / "data_scene_flow" / "training" / "image_3" / "000001_11.png"
    bad.write_bytes(bad.read_bytes()[:100])
    lines = []
    report = build(_cfg("flow2015"), flow_tree, tmp_path / "out", warn=lines.append)
    assert report.n_triplets == 2 and report.skipped_frames == 1
    manifest = Manifest.read(tmp_path / "out")
    (frame,) = manifest.skipped_frames
    assert frame["key"] == "000001/0000000011" and "000001_11.png" in frame["reason"]
    assert manifest.skipped_triplets[0]["key"] == "000001/0000000010"
    assert len(lines) == 1 and "000001_11.png" in lines[0]


def test_build_skips_image_of_another_size_naming_it(flow_tree, tmp_path):
    from kitti_prep.io.images import write_png

    odd = flow_tree / "data_scene_flow_multiview" / "training" / "image_2" / "000002_09.png"
    write_png(odd, np.zeros((41, 120, 3), np.uint8))
    report = build(_cfg("flow2015"), flow_tree, tmp_path / "out")
    assert report.n_triplets == 2
    (frame,) = Manifest.read(tmp_path / "out").skipped_frames
    assert "000002_09.png is 120x41 but its sequence 000002 is 120x40" in frame["reason"]


def test_build_preflight_names_every_missing_file(flow_tree, tmp_path):
    for name in ("000000_10.png", "000002_11.png"):
        os.remove(flow_tree / "data_scene_flow" / "training" / "image_3" / name)
    with pytest.raises(DataLayoutError) as err:
        build(_cfg("flow2015"), flow_tree, tmp_path / "out")
    assert "000000_10.png" in str(err.value) and "000002_11.png" in str(err.value)
    assert not (tmp_path / "out" / "manifest.json").exists()


def test_build_missing_root_is_a_layout_error(tmp_path):
    with pytest.raises(DataLayoutError, match="does not exist"):
        build(_cfg("flow2015"), tmp_path / "nowhere", tmp_path / "out")


def test_build_without_root_or_kitti_root(monkeypatch, tmp_path):
    monkeypatch.delenv("KITTI_ROOT", raising=False)
    with pytest.raises(DataLayoutError, match="KITTI_ROOT is not set"):
        build(_cfg("flow2015"), None, tmp_path / "out")


def test_build_uses_kitti_root_subdir(monkeypatch, tmp_path):
    make_flow2015_tree(tmp_path / "kitti" / "scene_flow", scenes=1)
    monkeypatch.setenv("KITTI_ROOT", str(tmp_path / "kitti"))
    assert build(_cfg("flow2015"), None, tmp_path / "out").n_triplets == 1


def test_build_missing_mask_file(flow_tree, tmp_path):
    with pytest.raises(DataLayoutError, match="mask file .*nope.json does not exist"):
        build(_cfg("flow2015"), flow_tree, tmp_path / "out", masks=tmp_path / "nope.json")


def test_build_rejects_bad_workers(flow_tree, tmp_path):
    with pytest.raises(ConfigError, match="workers must be >= 1"):
        build(_cfg("flow2015"), flow_tree, tmp_path / "out", workers=0)


def test_build_resume_reuses_complete_shards_and_gives_identical_samples(tmp_path):
    root = make_odometry_tree(tmp_path / "odo", frames=12)
    cfg = _cfg("odometry", "gt", frames_per_shard=4)
    first = build(cfg, root, tmp_path / "out")
    assert first.n_shards == 3 and first.n_triplets == 10
    shards = sorted((tmp_path / "out").glob("shard-*.h5"))
    before = {p.name: p.read_bytes() for p in shards}
    # a killed build: the last shard never finished, a temp file is left behind
    os.remove(shards[-1])
    (tmp_path / "out" / "shard-00002.h5.tmp").write_bytes(b"half")
    (tmp_path / "out" / "manifest.json").unlink()
    again = build(cfg, root, tmp_path / "out")
    assert again.tasks_reused == 2 and again.n_triplets == 10
    after = {p.name: p.read_bytes() for p in sorted((tmp_path / "out").glob("shard-*.h5"))}
    assert after == before
    assert not list((tmp_path / "out").glob("*.tmp"))
    assert verify(tmp_path / "out").ok


def test_build_chunks_overlap_so_every_centre_is_built_once(tmp_path):
    root = make_odometry_tree(tmp_path / "odo", frames=12)
    build(_cfg("odometry", "gt", frames_per_shard=4), root, tmp_path / "out")
    with ShardDataset(tmp_path / "out") as ds:
        keys = [ds[i]["key"] for i in range(len(ds))]
    assert sorted(keys) == [f"00/{i:010d}" for i in range(1, 11)]


def test_build_refuses_a_folder_of_another_config(flow_tree, tmp_path):
    build(_cfg("flow2015"), flow_tree, tmp_path / "out")
    other = _cfg("flow2015", compression="gzip", compression_opts=1)
    with pytest.raises(ConfigError, match="another configuration"):
        build(other, flow_tree, tmp_path / "out")
    assert build(other, flow_tree, tmp_path / "out", overwrite=True).n_triplets == 3


def test_build_second_build_into_same_folder_refuses(flow_tree, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    with open(out / ".lock", "w") as held:  # another open file holding the flock
        held.write(str(os.getppid()))
        held.flush()
        fcntl.flock(held, fcntl.LOCK_EX)
        with pytest.raises(OutputLockedError, match=f"in use by another build .*pid {os.getppid()}"):
            build(_cfg("flow2015"), flow_tree, out)


def test_build_takes_over_the_lock_file_of_a_live_pid_that_holds_no_lock(flow_tree, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / ".lock").write_text(str(os.getppid()))  # e.g. a dead build's pid reused since
    assert build(_cfg("flow2015"), flow_tree, out).n_triplets == 3
    assert not (out / ".lock").exists()


def test_build_takes_over_a_stale_lock(flow_tree, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / ".lock").write_text("999999999")
    assert build(_cfg("flow2015"), flow_tree, out).n_triplets == 3
    assert not (out / ".lock").exists()


def test_build_with_two_workers_equals_one(tmp_path, monkeypatch):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    root = make_odometry_tree(tmp_path / "odo", frames=12)
    cfg = _cfg("odometry", "gt", frames_per_shard=4)
    build(cfg, root, tmp_path / "one")
    build(cfg, root, tmp_path / "two", workers=2)
    for name in ("shard-00000.h5", "shard-00001.h5", "shard-00002.h5"):
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "two" / name).read_bytes()


def _spec(name, n, group=None):
    calib = StereoCalib(K=np.eye(3), baseline=0.5, size=(4, 4))
    return SequenceSpec(name, group or name, calib, tuple(FrameSpec(i, "", "") for i in range(n)))


def test_plan_tasks_packs_short_and_chunks_long_sequences():
    tasks = plan_tasks([_spec("a", 3), _spec("b", 3), _spec("c", 11), _spec("d", 2)], 6)
    assert [[(s.sequence, a, b) for s, a, b in t] for t in tasks] == [
        [("a", 0, 3), ("b", 0, 3)], [("c", 0, 8)], [("c", 6, 11)], [("d", 0, 2)]]


@pytest.mark.parametrize("fraction, expected", [(0.0, {"train"}), (1.0, {"val"})])
def test_assign_subset_extremes(fraction, expected):
    assert {assign_subset(f"drive{i}", fraction, 0) for i in range(20)} == expected


def test_assign_subset_is_by_group_and_stable():
    picks = [assign_subset(f"drive{i}", 0.3, 7) for i in range(200)]
    assert picks == [assign_subset(f"drive{i}", 0.3, 7) for i in range(200)]
    assert 0.2 < picks.count("val") / 200 < 0.4


def test_build_compares_egomotion_with_ground_truth_poses(tmp_path):
    """With no ego-motion (identity) the error equals the true motion: 100 % of the distance."""
    from kitti_prep.shards.summary import summarize

    root = make_odometry_tree(tmp_path / "odo", frames=6)
    build(_cfg("odometry", "none"), root, tmp_path / "out")
    ego = summarize(tmp_path / "out")["egomotion"]
    assert ego["vs_gt_pairs"] == 8
    assert ego["vs_gt_t_err_pct"] == pytest.approx(100.0)
    assert ego["vs_gt_r_err_mean_deg"] == pytest.approx(np.degrees(0.02), rel=1e-6)
