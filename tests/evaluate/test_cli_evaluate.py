"""``kitti-prep evaluate ...`` end to end on hand-made trees and preds.h5 files, and on real
tracking labels."""

import json
import re

import numpy as np
import pytest

from .evalfakes import BASELINE, FX, write_preds, write_scene
from kitti_prep.cli import main
from kitti_prep.evaluate.boxes import Box3D, motion_between
from kitti_prep.io.gt import write_disparity, write_flow
from kitti_prep.io.tracking import label_path, labels_by_frame, read_tracking_labels

H, W = 24, 40
DEPTH = 10.0
DISP = FX * BASELINE / DEPTH  # 35 px


def translation(x):
    T = np.eye(4, dtype=np.float32)
    T[0, 3] = x
    return T


def scene_gt():
    """Plane at 10 m; the camera moves 1 m right (flow -70 px); an object (obj_map 1) moves
    0.5 m right with it, so its pixels move -35 px."""
    obj = np.zeros((H, W), np.uint8)
    obj[8:14, 10:20] = 1
    flow = np.zeros((H, W, 2), np.float32)
    flow[..., 0] = np.where(obj > 0, -FX * 0.5 / DEPTH, -FX * 1.0 / DEPTH)
    valid = np.ones((H, W), bool)
    valid[0, :5] = False
    disp = np.full((H, W), DISP, np.float32)
    return {"disp_occ_0": disp, "disp_occ_0_valid": valid, "disp_occ_1": disp.copy(),
            "disp_occ_1_valid": valid.copy(), "flow_occ": flow, "flow_occ_valid": valid.copy(),
            "obj_map": obj}


def prediction(scene, object_motion=-0.5, disp_offset=0.0):
    gt = scene_gt()
    return {"key": f"{scene}/0000000010", "disp": np.full((H, W), DISP + disp_offset, np.float32),
            "instances": gt["obj_map"], "T_src_tgt": np.stack([np.eye(4), translation(-1.0)]),
            "pseudo_motion": np.stack([[np.eye(4), translation(object_motion)]]),
            "instance_class": np.array([3])}


@pytest.fixture
def tree(tmp_path):
    root = tmp_path / "scene_flow"
    for scene in ("000000", "000001"):
        write_scene(root, scene, scene_gt())
    return root


def run_json(capsys, argv):
    assert main(argv + ["--json", "-q"]) == 0
    return json.loads(capsys.readouterr().out)


def test_perfect_prediction_scores_zero_everywhere(tree, tmp_path, capsys):
    write_preds(tmp_path / "p.h5", [prediction("000000"), prediction("000001")])
    r = run_json(capsys, ["evaluate", "sceneflow", "--pred", str(tmp_path / "p.h5"),
                          "--root", str(tree)])
    assert r["images"] == 2
    for name in ("D1", "D2", "Fl", "SF"):
        assert r["metrics"][name]["all"] == 0.0 and r["metrics"][name]["fg"] == 0.0
        assert r["metrics"][name]["counts"]["n_all"] == 2 * (H * W - 5)
    r = run_json(capsys, ["evaluate", "depth", "--pred", str(tmp_path / "p.h5"),
                          "--root", str(tree)])
    assert r["abs_rel"] == pytest.approx(0.0, abs=1e-6) and r["a1"] == 1.0
    assert r["calibration"] == ["calib_cam_to_cam"] and r["max_depth"] == 80.0


def test_wrong_object_motion_makes_foreground_flow_bad(tree, tmp_path, capsys):
    write_preds(tmp_path / "p.h5", [prediction("000000", object_motion=0.0), prediction("000001")])
    r = run_json(capsys, ["evaluate", "sceneflow", "--pred", str(tmp_path / "p.h5"),
                          "--root", str(tree)])
    m = r["metrics"]
    assert m["Fl"]["bg"] == 0.0 and m["Fl"]["fg"] == pytest.approx(50.0)  # 60 of 120 fg pixels
    assert m["SF"]["fg"] == pytest.approx(50.0) and m["D1"]["all"] == 0.0 and m["D2"]["all"] == 0.0
    assert m["Fl"]["all"] == pytest.approx(100 * 60 / (2 * (H * W - 5)))
    assert r["per_image"][0]["Fl"]["fg"] == 100.0 and r["per_image"][1]["Fl"]["fg"] == 0.0


def test_disparity_table_maps_and_strip(tree, tmp_path, capsys):
    write_preds(tmp_path / "p.h5", [prediction("000000", disp_offset=4.0), prediction("000001")])
    maps = tmp_path / "maps"
    assert main(["evaluate", "disparity", "--pred", str(tmp_path / "p.h5"), "--root", str(tree),
                 "--maps", str(maps), "-q"]) == 0
    out = capsys.readouterr().out
    assert "D1" in out and "D2" in out and "50.00%" in out  # 4 px > 3 px and > 5 % of 35 px
    assert (maps / "D1" / "000000_10.png").is_file() and (maps / "D1_strip.png").is_file()
    from kitti_prep.io.images import read_rgb
    assert read_rgb(maps / "D1_strip.png").shape == (2 * H + 4, W, 3)


def test_result_folder_in_kitti_format(tree, tmp_path, capsys):
    gt = scene_gt()
    sub = tmp_path / "results"
    for scene in ("000000", "000001"):
        write_disparity(sub / "disp_0" / f"{scene}_10.png", gt["disp_occ_0"])
        write_disparity(sub / "disp_1" / f"{scene}_10.png", gt["disp_occ_1"])
        flow = gt["flow_occ"].copy()
        if scene == "000001":
            flow[..., 0] += 5.0  # every flow pixel bad (5 px > 3 px and > 5 % of 70 px)
        write_flow(sub / "flow" / f"{scene}_10.png", flow, np.ones((H, W), bool))
    r = run_json(capsys, ["evaluate", "sceneflow", "--pred-dir", str(sub), "--root", str(tree)])
    assert r["metrics"]["D1"]["all"] == 0.0 and r["metrics"]["Fl"]["all"] == pytest.approx(50.0)
    r = run_json(capsys, ["evaluate", "flow", "--pred-dir", str(sub), "--root", str(tree)])
    assert set(r["metrics"]) == {"Fl"}
    r = run_json(capsys, ["evaluate", "depth", "--pred-dir", str(sub), "--root", str(tree)])
    assert r["abs_rel"] == pytest.approx(0.0, abs=1e-6)


def test_no_interp_counts_missing_estimates(tree, tmp_path, capsys):
    gt = scene_gt()
    sub = tmp_path / "results"
    for scene in ("000000", "000001"):
        valid = np.ones((H, W), bool)
        valid[5, 10:20] = False  # a hole: filled with the neighbours' 35 px by default
        write_disparity(sub / "disp_0" / f"{scene}_10.png", gt["disp_occ_0"], valid)
    argv = ["evaluate", "disparity", "--pred-dir", str(sub), "--root", str(tree)]
    r = run_json(capsys, argv)
    assert r["metrics"]["D1"]["all"] == 0.0 and r["interpolate"] is True
    assert r["metrics"]["D1"]["density"] == pytest.approx(100 * (1 - 20 / (2 * (H * W - 5))))
    r = run_json(capsys, argv + ["--no-interp"])
    assert r["metrics"]["D1"]["counts"]["bad_all"] == 20


def oracle_rows(root, frames_t):
    """preds.h5 rows for tracking 0001 whose instances are the labelled 2D boxes of up to four
    cars and whose motions move each box at t exactly onto its box at t+1."""
    frames = labels_by_frame(read_tracking_labels(label_path(root, "0001")))
    rows = []
    for t in frames_t:
        nxt = {lab.track_id: lab for lab in frames[t + 1]}
        cars = [lab for lab in frames[t] if lab.type == "Car" and lab.truncated != 2
                and lab.track_id in nxt][:4]
        inst = np.zeros((375, 1242), np.uint8)
        motions = []
        for k, car in enumerate(sorted(cars, key=lambda c: -c.location[2]), start=1):
            l, top, r, b = np.round(car.bbox).astype(int)
            inst[top:b + 1, l:r + 1] = k
            motions.append([np.eye(4), motion_between(Box3D.from_label(car),
                                                      Box3D.from_label(nxt[car.track_id]))])
        rows.append({"key": f"0001/{t:010d}", "disp": np.ones((375, 1242), np.float32),
                     "instances": inst, "pseudo_motion": np.array(motions),
                     "instance_class": np.full(len(motions), 3)})
    return rows


def test_boxes_on_real_tracking_labels(shared_data, tmp_path, capsys):
    root = shared_data / "kitti_tracking"
    write_preds(tmp_path / "p.h5", oracle_rows(root, (10, 15)))
    argv = ["evaluate", "boxes", "--pred", str(tmp_path / "p.h5"), "--tracking-root", str(root),
            "--sequence", "0001"]
    r = run_json(capsys, argv)
    assert r["frames"] == [10, 15] and r["matched"] >= 6
    assert r["bev_iou"] == pytest.approx(1.0) and r["iou_3d"] == pytest.approx(1.0)
    assert main(argv + ["-q"]) == 0
    assert "bird view" in capsys.readouterr().out
    assert main(argv[:-1] + ["0016"]) == 2
    assert "no prediction key" in capsys.readouterr().err


def test_boxes_rows_at_shard_size_use_the_image_size(shared_data, tmp_path, capsys):
    import h5py

    root = shared_data / "kitti_tracking"
    rows = oracle_rows(root, (10, 11))
    for row in rows:  # what predict stores when the native size is unknown
        row["disp"], row["instances"] = row["disp"][::3, ::3], row["instances"][::3, ::3]
    write_preds(tmp_path / "p.h5", rows[:1])
    with h5py.File(tmp_path / "p.h5", "a") as f:
        f.attrs["size_source"] = "shard"
    argv = ["evaluate", "boxes", "--pred", str(tmp_path / "p.h5"), "--tracking-root", str(root),
            "--sequence", "0001"]
    r = run_json(capsys, argv)
    assert r["matched"] >= 3 and r["bev_iou"] == pytest.approx(1.0)
    write_preds(tmp_path / "p.h5", rows[1:])  # frame 11 has no image in the samples
    with h5py.File(tmp_path / "p.h5", "a") as f:
        f.attrs["size_source"] = "shard"
    assert main(argv + ["-q"]) == 2
    assert "000011.png is needed to know the native size" in capsys.readouterr().err


@pytest.mark.parametrize("case, message", [
    ("size", "has native size 41 x 24 px but the ground truth of scene 000000 is 40 x 24 px"),
    ("frame", "is frame 0000000011 of its scene"),
    ("gt", "missing ground truth: .*obj_map/000000_10.png"),
    ("both", "exactly one prediction source"),
    ("nofile", "none.h5 not found"),
    ("encoding", "disp_0/000000_10.png is not a KITTI disparity PNG: expected a 1-channel 16-bit"),
])
def test_evaluate_errors_are_one_line_exit_2(tree, tmp_path, capsys, case, message):
    pred = prediction("000000")
    if case == "size":
        pred["disp"] = np.full((H, W + 1), DISP, np.float32)
        pred["instances"] = np.zeros((H, W + 1), np.uint8)
    if case == "frame":
        pred["key"] = "000000/0000000011"
    write_preds(tmp_path / "p.h5", [pred])
    if case == "gt":
        (tree / "data_scene_flow" / "training" / "obj_map" / "000000_10.png").unlink()
    argv = ["evaluate", "disparity", "--pred", str(tmp_path / "p.h5"), "--root", str(tree)]
    if case == "both":
        argv += ["--pred-dir", str(tmp_path)]
    if case == "nofile":
        argv[3] = str(tmp_path / "none.h5")
    if case == "encoding":
        from kitti_prep.io.images import write_png
        write_png(tmp_path / "res" / "disp_0" / "000000_10.png", np.zeros((H, W), np.uint8))
        argv[2:4] = ["--pred-dir", str(tmp_path / "res")]
    assert main(argv + ["-q"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("kitti-prep: error:") and err.count("\n") == 1
    assert re.search(message, err), err


def test_low_resolution_prediction_is_brought_to_native_size(tree, tmp_path, capsys):
    pred = prediction("000000")
    pred["disp"] = np.full((H // 2, W // 2), DISP / 2, np.float32)  # half width: half disparity
    pred["size"] = (H, W)
    pred["instances"] = np.zeros((H // 2, W // 2), np.uint8)
    write_preds(tmp_path / "p.h5", [pred])
    r = run_json(capsys, ["evaluate", "disparity", "--pred", str(tmp_path / "p.h5"),
                          "--root", str(tree)])
    assert r["metrics"]["D1"]["all"] == 0.0


def test_evaluate_without_sub_command_prints_usage(capsys):
    assert main(["evaluate"]) == 2
    assert "disparity" in capsys.readouterr().err


def test_noc_ground_truth_counts_only_non_occluded_pixels(tmp_path, capsys):
    gt = scene_gt()
    noc = np.ones((H, W), bool)
    noc[:, :8] = False  # occluded band: not in the noc maps
    for name in ("disp_noc_0", "disp_noc_1"):
        gt[name], gt[name + "_valid"] = gt["disp_occ_0"], noc & gt["disp_occ_0_valid"]
    gt["flow_noc"], gt["flow_noc_valid"] = gt["flow_occ"], noc & gt["flow_occ_valid"]
    root = tmp_path / "sf"
    write_scene(root, "000000", gt)
    pred = prediction("000000")
    pred["disp"][:, :8] += 10.0  # bad only where the noc maps have no GT
    write_preds(tmp_path / "p.h5", [pred])
    args = ["evaluate", "sceneflow", "--pred", str(tmp_path / "p.h5"), "--root", str(root)]
    occ = run_json(capsys, args)
    assert occ["gt"] == "occ" and occ["metrics"]["D1"]["all"] > 0
    r = run_json(capsys, args + ["--gt", "noc"])
    assert r["gt"] == "noc" and r["metrics"]["D1"]["counts"]["n_all"] == int(noc.sum())
    assert r["metrics"]["SF"]["all"] == 0.0
    assert main(args + ["--gt", "noc", "--maps", str(tmp_path / "m"), "-q"]) == 0
    assert "over noc GT" in capsys.readouterr().out


def test_odometry_evaluation_is_registered(capsys):
    with pytest.raises(SystemExit):
        main(["evaluate", "--help"])
    assert "odometry" in capsys.readouterr().out


def test_rows_stored_at_shard_size_are_resized_with_their_intrinsics(tree, tmp_path, capsys):
    import h5py

    from .evalfakes import K_of
    from kitti_prep.geometry import scale_intrinsics

    pred = prediction("000000")
    small = (H // 2, W // 2)
    pred["disp"] = np.full(small, DISP / 2, np.float32)  # half width: half the disparity
    pred["instances"] = pred["instances"][::2, ::2]
    pred["K"] = scale_intrinsics(K_of((H, W)), (H, W), small)
    write_preds(tmp_path / "p.h5", [pred])
    args = ["evaluate", "sceneflow", "--pred", str(tmp_path / "p.h5"), "--root", str(tree)]
    assert main(args + ["-q"]) == 2  # claimed native: a size mismatch
    assert "has native size 20 x 12 px" in capsys.readouterr().err
    with h5py.File(tmp_path / "p.h5", "a") as f:
        f.attrs["size_source"] = "shard"  # what predict writes when the native size is unknown
    r = run_json(capsys, args)
    for name in ("D1", "D2", "Fl", "SF"):
        assert r["metrics"][name]["all"] == 0.0, name
