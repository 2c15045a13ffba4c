"""Split eigen_test: exactly the listed frames of a raw tree, as triplets where the neighbours
exist and the frame standing in for a missing one; the frames not there reported. Then the
documented chain build -> train -> predict -> evaluate depth --split eigen on synthetic drives
with scans made from the exact depth."""

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from kitti_prep.build.builder import build
from kitti_prep.cli import main
from kitti_prep.errors import DataLayoutError
from kitti_prep.io import eigen_test
from kitti_prep.io.calib import read_calib_file
from kitti_prep.io.velodyne import (
    raw_scan_path,
    read_velo_to_cam,
    velodyne_depth_map,
    write_velodyne,
)
from kitti_prep.synth import generate, load_ground_truth

REPO = Path(__file__).resolve().parents[2]
PIPELINE = REPO / "pipelines" / "eigen_test.toml"
DRIVE = "2011_09_26_drive_0002_sync"  # an Eigen test drive; the synthetic tree has frames 0..7


@pytest.fixture(scope="module")
def synth_raw(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth") / "raw"
    generate("raw", root, sequences=2, frames=8, size=(96, 320), sensor_noise=False)
    return root


def exact_scan(root, frame):
    """One scanner point per pixel centre (u, v) = (col, row) with the exact camera-2 depth."""
    gt = load_ground_truth(root, "raw", DRIVE)
    depth = gt.depth(frame).astype(np.float64)
    h, w = depth.shape
    date = root / "2011_09_26"
    cam = read_calib_file(date / "calib_cam_to_cam.txt")
    P2 = cam["P_rect_02"].reshape(3, 4)
    R_rect = np.eye(4)
    R_rect[:3, :3] = cam["R_rect_00"].reshape(3, 3)
    rows, cols = np.nonzero(np.isfinite(depth))
    z = depth[rows, cols]
    K = P2[:, :3]
    X_cam2 = (np.linalg.inv(K) @ np.stack([cols * z, rows * z, z])).T
    X_cam0 = X_cam2 - np.linalg.solve(K, P2[:, 3])  # rectified camera 0
    homog = np.hstack([X_cam0, np.ones((len(z), 1))])
    X_velo = (np.linalg.inv(R_rect @ read_velo_to_cam(date / "calib_velo_to_cam.txt")) @ homog.T).T
    return np.hstack([X_velo[:, :3], np.zeros((len(z), 1))]).astype(np.float32), depth


def test_report_names_every_listed_frame_not_there(synth_raw):
    r = eigen_test.report(synth_raw)
    assert (r["listed"], r["centres"], r["lone"], len(r["missing"])) == (697, 3, 1, 694)
    assert f"2011_09_26/{DRIVE} 69 (no image_02/image_03 frame 0000000069)" in r["missing"]
    assert "2011_10_03/2011_10_03_drive_0047_sync 96 (drive 2011_10_03/2011_10_03_drive_0047_sync " \
           "not found)" in r["missing"]
    specs = eigen_test.sequences(synth_raw)
    assert [s.sequence for s in specs] == [DRIVE]
    assert specs[0].triplet_centres == (0, 3, 6) and specs[0].lone_centres
    assert [f.index for f in specs[0].frames] == list(range(8))


def test_build_makes_the_listed_frames_and_lone_ones(synth_raw, tmp_path):
    split = tmp_path / "split.txt"
    split.write_text(f"2011_09_26/{DRIVE} 0 l\n2011_09_26/{DRIVE} 4 l\n2011_09_26/{DRIVE} 7 l\n"
                     f"2011_09_26/{DRIVE} 40 l\n")
    from kitti_prep.stages.pipeline_config import load_pipeline

    config = load_pipeline(PIPELINE)
    config = type(config)(**{**config.__dict__, "reader_options": {"split_file": str(split)}})
    warnings = []
    report = build(config, synth_raw, tmp_path / "shards", warn=warnings.append)
    assert report.n_triplets == 3 and report.n_frames == 7  # 0, 1, 3, 4, 5, 6, 7
    with h5py.File(tmp_path / "shards" / "shard-00000.h5", "r") as f:
        keys = [k.decode() for k in f["triplets/key"][()]]
        frames = [k.decode() for k in f["frames/key"][()]]
        rows = f["triplets/frames"][()]
        ok = f["triplets/vo_ok"][()]
        T = f["triplets/T_src_tgt"][()]
    assert keys == [f"{DRIVE}/{i:010d}" for i in (0, 4, 7)]
    assert [frames[i][-2:] for i in rows.ravel()] == ["00", "00", "01", "03", "04", "05",
                                                      "06", "07", "07"]
    assert ok.tolist() == [[False, True], [True, True], [True, False]]
    assert np.array_equal(T[0, 0], np.eye(4)) and np.array_equal(T[2, 1], np.eye(4))
    assert warnings[0] == f"eigen_test: not built: 2011_09_26/{DRIVE} 40 (no image_02/image_03 " \
                          f"frame 0000000040)"
    assert "1 of the 4 listed frames are not there" in warnings[1]
    manifest = json.loads((tmp_path / "shards" / "manifest.json").read_text())
    assert manifest["info"]["eigen_test"]["lone"] == 2
    counts = manifest["info"]["counts"]
    assert (counts["triplets"], counts["lost_at_ends"], counts["lost_at_gaps"]) == (3, 0, 0)
    assert manifest["assignment"] == {DRIVE: "val"}
    assert main(["verify", str(tmp_path / "shards")]) == 0


def test_nothing_there_is_one_line(tmp_path, capsys):
    (tmp_path / "raw" / "2011_09_26").mkdir(parents=True)
    with pytest.raises(DataLayoutError, match=r"none of the 697 listed frames is there \(first: "
                                              r"2011_09_26/2011_09_26_drive_0002_sync 69"):
        eigen_test.preflight(tmp_path / "raw")
    assert main(["build", "--split", str(PIPELINE), "--root", str(tmp_path / "raw"), "--out",
                 str(tmp_path / "s"), "--quiet"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_scan_from_exact_depth_projects_back_to_it(synth_raw):
    pts, depth = exact_scan(synth_raw, 3)
    got = velodyne_depth_map(synth_raw / "2011_09_26", _write(synth_raw, 3, pts), vel_depth=False)
    h, w = depth.shape
    # the map's pixel (r, c) holds the point of pixel centre (c + 1, r + 1): the KITTI "- 1";
    # its first and last columns are left out (sub2ind's shared indices join them)
    inner = got[: h - 1, 1 : w - 2]
    want = depth[1:, 2 : w - 1]
    finite = np.isfinite(want)
    assert np.allclose(inner[finite], want[finite], rtol=1e-5)
    assert (inner[~finite] == 0).all()
    eigen = velodyne_depth_map(synth_raw / "2011_09_26", raw_scan_path(synth_raw / "2011_09_26"
                                                                       / DRIVE, 3))
    # the Eigen ground truth holds the scanner's forward distance x of the same points
    x = np.full(depth.shape, np.nan)
    rows, cols = np.nonzero(np.isfinite(depth))
    x[rows, cols] = pts[:, 0]
    assert np.array_equal(eigen[: h - 1, 1 : w - 2][finite], x[1:, 2 : w - 1][finite])
    gap = eigen[: h - 1, 1 : w - 2][finite] - want[finite]
    assert 0 < gap.min() and gap.max() < 0.35  # the scanner sits ~0.27 m behind the cameras


def _write(root, frame, pts):
    path = raw_scan_path(root / "2011_09_26" / DRIVE, frame)
    write_velodyne(path, pts)
    return path


@pytest.mark.train
def test_build_predict_evaluate_chain(synth_raw, tmp_path, capsys):
    # the synthetic drives come with their velodyne scans (kitti_prep.synth.lidar)
    shards, run, preds = tmp_path / "shards", tmp_path / "run", tmp_path / "preds.h5"
    assert main(["build", "--split", str(PIPELINE), "--root", str(synth_raw), "--out",
                 str(shards), "--quiet"]) == 0
    assert main(["train", "--shards", str(shards), "--stage", "depth", "--steps", "1", "--out",
                 str(run), "--encoder", "resnet18", "--base-width", "4", "--subset", "all",
                 "--batch", "1", "-q"]) == 0
    assert main(["predict", "--checkpoint", str(run / "checkpoint.pt"), "--shards", str(shards),
                 "--out", str(preds), "-q"]) == 0
    capsys.readouterr()
    assert main(["evaluate", "depth", "--split", "eigen", "--root", str(synth_raw), "--pred",
                 str(preds), "--median-scaling", "--json", "--quiet"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["images"] == 3 and result["frames"] == 697 and len(result["missing_gt"]) == 694
    assert 0 < result["abs_rel"] < 1 and result["ratio_std"] >= 0


def test_plan_of_the_61_drives_makes_the_697_frames():
    from kitti_prep.stages.pipeline_config import load_pipeline
    from kitti_prep.build.counts import plan_from_file

    c = plan_from_file(load_pipeline(PIPELINE), REPO / "data" / "kitti_raw_drive_lengths.txt")
    assert (c["triplets"], c["sequences_read"], c["excluded"]["sequences"]) == (697, 28, 33)
    assert c["val"]["triplets"] == 697 and c["lost_at_ends"] == 0
