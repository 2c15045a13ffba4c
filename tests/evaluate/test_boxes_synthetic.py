"""``kitti-prep evaluate boxes`` on the synthetic tracking split: a prediction made of the
generator's exact ground truth (instances = object id maps, pseudo motions, ego-motion) moves
every labelled vehicle onto its next-frame box."""

import json

import h5py
import numpy as np
import pytest

from .evalfakes import write_preds
from kitti_prep.cli import main
from kitti_prep.evaluate.box_motion import evaluable_labels
from kitti_prep.io import tracking

FRAMES = 4
SEQ = "0000"


@pytest.fixture(scope="module")
def tracking_tree(tmp_path_factory):
    from kitti_prep.synth import generate

    root = tmp_path_factory.mktemp("tracking")
    # seed 3: the ego drives ~1.3 m per frame and three labelled cars move
    generate("tracking", root, seed=3, frames=FRAMES, sequences=1, size=(188, 620),
             sensor_noise=False)
    return root


def exact_prediction(gt, t, object_motion=True):
    """One preds.h5 row (brief format, native size) of tracking frame ``t`` from the exact GT."""
    ids = gt.object_ids(t)
    present = [o for o in gt.objects if (ids == o.id).any()]
    assert 0 < len(present) < 256
    inst = np.zeros(ids.shape, np.uint8)
    motions = []
    for k, o in enumerate(present, start=1):
        inst[ids == o.id] = k
        pair = []
        for s in (t - 1, t + 1):
            if s not in gt.frames:
                pair.append(np.eye(4))
            elif object_motion:
                pair.append(gt.pseudo_motion(o.id, t, s))
            else:
                pair.append(gt.T_src_tgt(t, s))
        motions.append(pair)
    disp, valid = gt.disparity(t)
    depth = np.where(valid, gt.depth(t), 1e4)
    T = [gt.T_src_tgt(t, s) if s in gt.frames else np.eye(4) for s in (t - 1, t + 1)]
    return {"key": f"{SEQ}/{t:010d}", "disp": disp, "depth": depth.astype(np.float32), "K": gt.K,
            "instances": inst, "T_src_tgt": np.stack(T), "pseudo_motion": np.array(motions),
            "instance_class": np.array([o.category for o in present])}


def write_exact_preds(path, root, object_motion=True):
    from kitti_prep.synth import load_ground_truth

    gt = load_ground_truth(root, "tracking", SEQ)
    write_preds(path, [exact_prediction(gt, t, object_motion) for t in gt.frames[:-1]])
    with h5py.File(path, "a") as f:  # the synthetic rig's baseline, not the fakes' constant
        f["baseline"][...] = gt.baseline
    return gt


def evaluate_boxes(capsys, pred, root):
    assert main(["evaluate", "boxes", "--pred", str(pred), "--tracking-root", str(root),
                 "--sequence", SEQ, "--json", "-q"]) == 0
    return json.loads(capsys.readouterr().out)


def test_boxes_synthetic_exact_motion_gives_iou_one(tracking_tree, tmp_path, capsys):
    gt = write_exact_preds(tmp_path / "p.h5", tracking_tree)
    r = evaluate_boxes(capsys, tmp_path / "p.h5", tracking_tree)
    assert r["frames"] == list(range(FRAMES - 1))
    # every evaluable label is matched but the degenerate ones (a box one pixel row or column
    # high/wide has zero area: no 2D IoU, in the evaluation's pixel-centre convention)
    labels = tracking.labels_by_frame(
        tracking.read_tracking_labels(tracking.label_path(tracking_tree, SEQ)))
    pairs = [a for t in r["frames"] for a, _ in evaluable_labels(labels[t], labels[t + 1])]
    flat = [a for a in pairs if a.bbox[2] == a.bbox[0] or a.bbox[3] == a.bbox[1]]
    assert r["labels"] == len(pairs) >= 30
    assert r["matched"] == len(pairs) - len(flat) and len(flat) < len(pairs) // 4
    assert all(o["iou_2d"] == 1.0 for o in r["objects"])
    # measured: min bird's-view IoU 0.99983, min 3D IoU 0.99980 (6-decimal label text, the
    # objects' pitch/roll dropped from the upright boxes, cam 2 motions applied in cam 0)
    assert min(o["bev_iou"] for o in r["objects"]) > 0.999
    assert min(o["iou_3d"] for o in r["objects"]) > 0.999
    moving = {i for t in gt.frames[:-1] for i in gt.moving_objects(t, t + 1)}
    rows = [o for o in r["objects"] if o["track_id"] in moving]
    assert len(rows) >= 3
    # the ego-motion-only row: moving cars' boxes stay behind
    assert max(o["static_iou_3d"] for o in rows) < 0.8
    assert r["static_iou_3d"] < r["iou_3d"] - 0.02
    still = [o for o in r["objects"] if o["track_id"] not in moving]
    assert min(o["static_iou_3d"] for o in still) > 0.999


def test_boxes_synthetic_ego_motion_only_is_lower(tracking_tree, tmp_path, capsys):
    write_exact_preds(tmp_path / "p.h5", tracking_tree)
    exact = evaluate_boxes(capsys, tmp_path / "p.h5", tracking_tree)
    write_exact_preds(tmp_path / "ego.h5", tracking_tree, object_motion=False)
    ego = evaluate_boxes(capsys, tmp_path / "ego.h5", tracking_tree)
    assert ego["matched"] == exact["matched"]
    assert ego["iou_3d"] == pytest.approx(ego["static_iou_3d"], abs=1e-6)
    assert ego["iou_3d"] < exact["iou_3d"] - 0.02 and ego["bev_iou"] < exact["bev_iou"] - 0.02
    moved = {(o["frame"], o["track_id"]): o for o in exact["objects"]
             if o["static_iou_3d"] < 0.999}
    assert len(moved) >= 3
    for o in ego["objects"]:
        if (o["frame"], o["track_id"]) in moved:
            assert o["iou_3d"] < 0.8 and moved[o["frame"], o["track_id"]]["iou_3d"] > 0.999
