"""The paper's box evaluation end to end on the synthetic linked trees: ``synth --split
flow2015_tracking`` plants scene flow 2015 pairs inside and outside tracking sequences cut from
the raw drives; the build finds exactly the planted pairs; ``evaluate boxes`` scores them all at
once in the Table 1 layout."""

import json

import h5py
import pytest

from .evalfakes import write_preds
from kitti_prep.build.builder import build
from kitti_prep.cli import main
from kitti_prep.stages.pipeline_config import load_pipeline
from kitti_prep.errors import ConfigError, CorruptFileError, DataLayoutError
from kitti_prep.evaluate.box_pairs import pair_keys
from kitti_prep.io.raw_mapping import TrackingLocation
from kitti_prep.synth.write_linked import cut, planted_pairs
from .test_boxes_synthetic import exact_prediction

DRIVES, FRAMES = 2, 8


@pytest.fixture(scope="module")
def linked(tmp_path_factory):
    from kitti_prep.synth import generate

    root = tmp_path_factory.mktemp("linked")
    report = generate("flow2015_tracking", root, seed=3, frames=FRAMES, sequences=DRIVES,
                      size=(96, 320), sensor_noise=False)
    out = tmp_path_factory.mktemp("shards")
    config = load_pipeline("flow2015_tracking").with_stage_params("egomotion", source="none")
    build(config, root, out, masks=root / "masks.json")
    return root, out, report.sequences


def test_build_finds_exactly_the_planted_pairs(linked):
    root, out, drives = linked
    manifest = json.loads((out / "manifest.json").read_text())
    info = manifest["info"]["flow2015_tracking"]
    planted = planted_pairs(DRIVES, FRAMES)
    assert [(p["scene"], p["sequence"], p["frame"]) for p in info["pair_list"]] == planted
    for k, drive in enumerate(drives):
        loc = info["locations"][f"{k:04d}"]
        offset, n = cut(k, FRAMES)
        assert (loc["drive"], loc["offset"], loc["frames"]) == (drive, offset, n)
        assert loc["method"] == "oxts" and loc["equal"] == loc["compared"] == n
    assert info["unlocated"] == {}
    with h5py.File(out / "shard-00000.h5") as f:
        keys = sorted(k.decode() for k in f["triplets/key"][...])
    assert keys == sorted(f"{s}/{t:010d}" for _, s, t in planted)
    assert pair_keys(out) == [f"{s}/{t:010d}" for _, s, t in planted]
    assert manifest["skipped"] == {"frames": [], "triplets": []}


def test_scene_images_are_the_raw_frames(linked):
    root, _, drives = linked
    scene, seq, t = planted_pairs(DRIVES, FRAMES)[0]
    offset, _ = cut(int(seq), FRAMES)
    raw = root / "raw" / "2011_09_26" / drives[int(seq)] / "image_02" / "data"
    sf = root / "scene_flow" / "data_scene_flow" / "training" / "image_2"
    trk = root / "tracking" / "training" / "image_02" / seq
    for j in (0, 1):
        raw_bytes = (raw / f"{t + offset + j:010d}.png").read_bytes()
        assert (sf / f"{scene:06d}_{10 + j}.png").read_bytes() == raw_bytes
        assert (trk / f"{t + j:06d}.png").read_bytes() == raw_bytes


def _exact_preds(path, root, drives, keys):
    from kitti_prep.synth import load_ground_truth

    rows = []
    for key in keys:
        seq, frame = key.split("/")
        offset, _ = cut(int(seq), FRAMES)
        gt = load_ground_truth(root, "flow2015_tracking", drives[int(seq)])
        row = exact_prediction(gt, int(frame) + offset)
        rows.append({**row, "key": key})
    write_preds(path, rows)


def test_evaluate_boxes_scores_all_pairs_at_once(linked, tmp_path, capsys):
    root, out, drives = linked
    keys = pair_keys(out)
    extra = "0000/0000000002"  # a tracking frame that is no pair: left out with --pairs
    _exact_preds(tmp_path / "p.h5", root, drives, keys[1:] + [extra])
    args = ["evaluate", "boxes", "--pred", str(tmp_path / "p.h5"),
            "--tracking-root", str(root / "tracking"), "--pairs", str(out), "-q"]
    assert main(args + ["--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["keys"] == keys[1:] and r["missing_pairs"] == [keys[0]]
    assert set(r["per_sequence"]) == {"0000", "0001"}
    assert r["matched"] >= 4 and min(o["bev_iou"] for o in r["objects"]) > 0.999
    assert main(args) == 0
    text = capsys.readouterr().out.splitlines()
    assert text[0] == (f"boxes: {len(keys) - 1} temporal pairs (flow2015 and tracking training), "
                       f"{r['matched']} objects")
    assert text[2].startswith("ego-motion only") and text[3].startswith("predicted motion")
    assert f"{r['bev_iou']:9.4f}" in text[3]
    assert text[4] == (f"pairs: {len(keys) - 1} in 2 tracking sequence(s) of {len(keys)} in the "
                       "set (1 without a prediction)")
    # without --pairs every tracking key is scored, the extra frame too
    assert main(args[:-3] + ["--json", "-q"]) == 0
    everything = json.loads(capsys.readouterr().out)
    assert everything["keys"] == keys[1:] + [extra]


def test_pair_keys_errors(tmp_path):
    with pytest.raises(DataLayoutError, match="no manifest"):
        pair_keys(tmp_path)
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(CorruptFileError, match="not valid JSON"):
        pair_keys(tmp_path)
    (tmp_path / "manifest.json").write_text('{"info": {}}')
    with pytest.raises(ConfigError, match="not of a flow2015_tracking build"):
        pair_keys(tmp_path / "manifest.json")


def test_evaluate_boxes_no_pair_predicted(linked, tmp_path, capsys):
    root, out, drives = linked
    _exact_preds(tmp_path / "p.h5", root, drives, ["0000/0000000002"])
    assert main(["evaluate", "boxes", "--pred", str(tmp_path / "p.h5"), "--tracking-root",
                 str(root / "tracking"), "--pairs", str(out)]) == 2
    assert "is one of the 4 pairs" in capsys.readouterr().err


def test_evaluate_boxes_all_sequences_needs_tracking_keys(tmp_path, capsys, linked):
    root, _, _ = linked
    _exact_preds(tmp_path / "p.h5", root, linked[2], ["0000/0000000003"])
    with h5py.File(tmp_path / "p.h5", "a") as f:
        f["key"][0] = "drive_x/0000000003"
    assert main(["evaluate", "boxes", "--pred", str(tmp_path / "p.h5"), "--tracking-root",
                 str(root / "tracking")]) == 2
    assert "belongs to a tracking sequence" in capsys.readouterr().err


def test_inspect_says_how_each_sequence_was_located(linked, capsys):
    _, out, drives = linked
    assert main(["inspect", str(out)]) == 0
    text = capsys.readouterr().out
    assert "flow2015 and tracking pairs: 4 pairs of 4 scenes in 2 tracking sequences" in text
    offset, n = cut(1, FRAMES)
    assert f"  0001  {drives[1]} +{offset}  (oxts, {n}/{n} equal; {n} frames, 2 pairs)" in text


def test_synth_linked_needs_enough_frames(tmp_path, capsys):
    assert main(["synth", "--split", "flow2015_tracking", "--out", str(tmp_path), "--frames", "7",
                 "-q"]) == 2
    assert "flow2015_tracking drives need at least 8 frames" in capsys.readouterr().err


def test_sequence_without_oxts_is_located_by_its_images(linked, tmp_path):
    import shutil

    from kitti_prep.io import flow2015_tracking

    root, _, drives = linked
    copy = tmp_path / "kitti"
    shutil.copytree(root / "tracking", copy / "tracking")
    shutil.copytree(root / "scene_flow" / "devkit", copy / "scene_flow" / "devkit")
    shutil.copytree(root / "raw", copy / "raw",
                    ignore=shutil.ignore_patterns("image_00", "image_01", "image_03"))
    (copy / "tracking" / "training" / "oxts" / "0001.txt").unlink()
    locations, pairs, unlocated = flow2015_tracking.locate(copy)
    assert set(locations) == {"0000"}
    assert unlocated == {"0001": "no training/oxts file (image_match is off)"}
    locations, pairs, unlocated = flow2015_tracking.locate(copy, image_match=True)
    offset, n = cut(1, FRAMES)
    assert locations["0001"] == TrackingLocation("0001", drives[1], offset, n, "image", n, n)
    assert [(p.scene, p.sequence, p.frame) for p in pairs] == planted_pairs(DRIVES, FRAMES)
    assert unlocated == {}
