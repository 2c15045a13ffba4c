"""On the synthetic flow2015 tree: a prediction made of the generator's exact ground truth
(depth, ego-motion, per-part rigid motions) scores 0 % everywhere from the command line."""

import json

import numpy as np
import pytest

from .evalfakes import write_preds
from kitti_prep.cli import main
from kitti_prep.geometry import invert

SCENES = ("000000", "000001")


@pytest.fixture(scope="module")
def synth_tree(tmp_path_factory):
    from kitti_prep.synth.generate import generate

    root = tmp_path_factory.mktemp("synth")
    generate("flow2015", root, seed=1, frames=3, sequences=len(SCENES), size=(96, 320),
             sensor_noise=False)
    return root


def exact_prediction(root, scene, object_motion=True):
    from kitti_prep.synth.groundtruth import load_ground_truth

    gt = load_ground_truth(root, "flow2015", scene)
    depth = gt.depth(10).astype(np.float64)
    sky = ~np.isfinite(depth)
    parts = gt.part_ids(10)
    T_w_c0, T_w_c1 = gt.T_world_cam(10), gt.T_world_cam(11)
    P0, P1 = gt.T_world_part(10), gt.T_world_part(11)
    ego = invert(T_w_c1) @ T_w_c0  # camera t -> camera t+1
    ids = [p for p in np.unique(parts) if p]
    assert 0 < len(ids) < 256
    inst = np.zeros(parts.shape, np.uint8)
    motions = []
    for k, p in enumerate(ids, start=1):
        inst[parts == p] = k
        part_motion = invert(T_w_c1) @ P1[p] @ invert(P0[p]) @ T_w_c0 if object_motion else ego
        motions.append([np.eye(4), part_motion])
    disp = np.where(sky, 0.0, gt.K[0, 0] * gt.baseline / np.where(sky, 1.0, depth))
    return {"key": f"{scene}/0000000010", "disp": disp.astype(np.float32),
            "depth": np.where(sky, 1e4, depth).astype(np.float32), "K": gt.K, "instances": inst,
            "T_src_tgt": np.stack([invert(ego), ego]), "pseudo_motion": np.array(motions),
            "instance_class": np.full(len(ids), 3)}


def evaluate(capsys, *argv):
    assert main(["evaluate", *argv, "--json", "-q"]) == 0
    return json.loads(capsys.readouterr().out)


def test_exact_ground_truth_scores_zero_percent(synth_tree, tmp_path, capsys):
    write_preds(tmp_path / "p.h5", [exact_prediction(synth_tree, s) for s in SCENES])
    args = ("--pred", str(tmp_path / "p.h5"), "--root", str(synth_tree))
    r = evaluate(capsys, "sceneflow", *args)
    for name in ("D1", "D2", "Fl", "SF"):
        m = r["metrics"][name]
        assert (m["bg"], m["fg"], m["all"]) == (0.0, 0.0, 0.0), name
        assert m["counts"]["n_fg"] > 0 and m["counts"]["n_bg"] > 0
    assert evaluate(capsys, "disparity", *args)["metrics"]["D1"]["all"] == 0.0
    assert evaluate(capsys, "flow", *args)["metrics"]["Fl"]["all"] == 0.0
    depth = evaluate(capsys, "depth", *args)
    assert depth["abs_rel"] < 2e-3 and depth["a1"] == 1.0  # 1/256 px disparity quantisation


def test_ego_motion_only_fails_on_the_moving_objects(synth_tree, tmp_path, capsys):
    write_preds(tmp_path / "p.h5",
                [exact_prediction(synth_tree, s, object_motion=False) for s in SCENES])
    r = evaluate(capsys, "sceneflow", "--pred", str(tmp_path / "p.h5"), "--root", str(synth_tree))
    m = r["metrics"]
    assert m["D1"]["all"] == 0.0  # the depth is still exact
    assert m["Fl"]["fg"] > 10.0 and m["SF"]["fg"] >= m["Fl"]["fg"]
