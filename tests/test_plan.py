"""The sample-count planner: drive-lengths files in both formats, the split's exclusions, frames
lost at ends and gaps, train/val by drive, ``kitti-prep plan``, and a build's manifest counts
agreeing with what it wrote."""

import json

import pytest

from .fake_kitti import make_odometry_tree
from kitti_prep.build.builder import build
from kitti_prep.build.subsets import assign_subset
from kitti_prep.cli import main
from kitti_prep.stages.pipeline_config import load_pipeline
from kitti_prep.errors import CorruptFileError, DataLayoutError
from kitti_prep.build.counts import plan_counts, plan_from_file, read_drive_lengths


def test_read_drive_lengths_counts_format(tmp_path):
    f = tmp_path / "d.txt"
    f.write_text("# drive frames\n2011_09_26/2011_09_26_drive_0001_sync 5\n\n"
                 "2011_09_26_drive_0002 3  # no _sync\ntesting_000000 21\n")
    assert read_drive_lengths(f) == {"2011_09_26_drive_0001_sync": [0, 1, 2, 3, 4],
                                     "2011_09_26_drive_0002_sync": [0, 1, 2],
                                     "testing_000000": list(range(21))}


def test_read_drive_lengths_frame_per_line_formats(tmp_path):
    md2 = tmp_path / "md2.txt"  # monodepth2's split files: both cameras of a frame count once
    md2.write_text("2011_09_26/2011_09_26_drive_0001_sync 5 l\n"
                   "2011_09_26/2011_09_26_drive_0001_sync 5 r\n"
                   "2011_09_26/2011_09_26_drive_0001_sync 2 l\n")
    assert read_drive_lengths(md2) == {"2011_09_26_drive_0001_sync": [2, 5]}
    sfm = tmp_path / "sfm.txt"  # SfMLearner / train_mapping.txt style
    sfm.write_text("2011_09_26 2011_09_26_drive_0009_sync 0000000354\n"
                   "2011_09_26 2011_09_26_drive_0009_sync 0000000353\n")
    assert read_drive_lengths(sfm) == {"2011_09_26_drive_0009_sync": [353, 354]}
    smsf = tmp_path / "smsf.txt"  # a 10-digit number is a frame, not a length
    smsf.write_text("2011_09_26_drive_0096_sync 0000000000\n2011_09_26_drive_0096_sync 0000000001\n")
    assert read_drive_lengths(smsf) == {"2011_09_26_drive_0096_sync": [0, 1]}


@pytest.mark.parametrize("text, message", [
    ("2011_09_26_drive_0001_sync five\n", "line 1 reads '2011_09_26_drive_0001_sync five'"),
    ("a b c d\n", "expected '<drive> <frames>'"),
    ("2011_09_26_drive_0001_sync 5\n2011_09_26/2011_09_26_drive_0001_sync 5 l\n",
     "line 2 mixes"),
    ("# nothing\n", "lists no sequence"),
])
def test_read_drive_lengths_errors(tmp_path, text, message):
    (tmp_path / "d.txt").write_text(text)
    with pytest.raises(CorruptFileError, match=message):
        read_drive_lengths(tmp_path / "d.txt")


def test_read_drive_lengths_missing_file(tmp_path):
    with pytest.raises(DataLayoutError, match="drive lengths file .* does not exist"):
        read_drive_lengths(tmp_path / "nope.txt")


def test_plan_counts_ends_gaps_and_groups():
    c = plan_counts({"a": [0, 1, 2, 3, 5, 6, 7], "b": [0, 1], "c": [4, 5, 6]},
                    val_fraction=0.0, seed=0)
    # a: centres 1, 2, 6; ends 0, 7; gaps 3, 5. b: no centre, ends 0, 1. c: centre 5, ends 4, 6.
    assert (c["triplets"], c["lost_at_ends"], c["lost_at_gaps"]) == (4, 6, 2)
    assert c["frames_read"] == 12 and c["train"]["triplets"] == 4 and c["val"]["groups"] == 0
    allowed = plan_counts({"s": [9, 10, 11, 20, 21]}, val_fraction=1.0, seed=0,
                          centres={"s": (10, 21)})
    assert (allowed["triplets"], allowed["lost_at_ends"], allowed["val"]["triplets"]) == (1, 1, 1)


def test_plan_raw_excludes_scene_flow_drives_and_assigns_by_drive(tmp_path):
    names = [f"2011_09_26_drive_{n:04d}_sync" for n in range(1, 21)]
    f = tmp_path / "d.txt"
    f.write_text("".join(f"{name} {10 + i}\n" for i, name in enumerate(names)))
    c = plan_from_file(load_pipeline("raw"), f)
    flow = {"2011_09_26_drive_0005_sync", "2011_09_26_drive_0009_sync",
            "2011_09_26_drive_0011_sync", "2011_09_26_drive_0013_sync",
            "2011_09_26_drive_0014_sync", "2011_09_26_drive_0015_sync",
            "2011_09_26_drive_0017_sync", "2011_09_26_drive_0018_sync",
            "2011_09_26_drive_0019_sync"}
    kept = {name: 10 + i for i, name in enumerate(names) if name not in flow}
    assert c["excluded"]["sequences"] == 9
    assert c["excluded"]["frames"] == sum(10 + i for i, n in enumerate(names) if n in flow)
    assert c["sequences_read"] == 11 and c["frames_read"] == sum(kept.values())
    assert c["triplets"] == sum(n - 2 for n in kept.values())
    val = [n for n in kept if assign_subset(n, 0.1, 0) == "val"]
    assert c["val"]["triplets"] == sum(kept[n] - 2 for n in val)
    assert c["val"]["groups"] == len(val)
    assert c["source"] == str(f)


def test_plan_multiview_testing_scenes(tmp_path):
    f = tmp_path / "mv.txt"
    f.write_text("".join(f"{s}_{k:06d} 21\n" for s in ("training", "testing") for k in range(200)))
    c = plan_from_file(load_pipeline("flow2015_multiview"), f)
    assert c["triplets"] == 200 * 19 and c["excluded"]["sequences"] == 200
    assert c["train"]["triplets"] + c["val"]["triplets"] == 3800


def test_plan_everything_excluded(tmp_path):
    (tmp_path / "d.txt").write_text("2011_09_26_drive_0005_sync 30\n")
    with pytest.raises(DataLayoutError, match="every listed sequence .* excluded by split raw"):
        plan_from_file(load_pipeline("raw"), tmp_path / "d.txt")


def test_plan_command(tmp_path, capsys):
    (tmp_path / "d.txt").write_text("2011_09_26_drive_0001_sync 108\n"
                                    "2011_09_26_drive_0005_sync 154\n")
    assert main(["plan", "--drive-lengths", str(tmp_path / "d.txt")]) == 0
    text = capsys.readouterr().out
    assert "excluded             1 sequences, 154 frames: scene flow 2015 drives" in text
    assert "triplets             106" in text
    assert main(["plan", "--drive-lengths", str(tmp_path / "d.txt"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["triplets"] == 106
    assert main(["plan", "--drive-lengths", str(tmp_path / "nope.txt")]) == 2
    assert "drive lengths file" in capsys.readouterr().err


def test_build_manifest_counts_match_what_was_written(tmp_path, capsys):
    root = make_odometry_tree(tmp_path / "odo", frames=8, skip=(4,))
    cfg = load_pipeline("odometry").with_stage_params("egomotion", source="gt")
    report = build(cfg, root, tmp_path / "out")
    counts = json.loads((tmp_path / "out" / "manifest.json").read_text())["info"]["counts"]
    assert counts["triplets"] == report.n_triplets == 3
    assert (counts["frames_read"], counts["lost_at_ends"], counts["lost_at_gaps"]) == (7, 2, 2)
    assert main(["inspect", str(tmp_path / "out")]) == 0
    assert "lost at gaps         2 frames" in capsys.readouterr().out


def test_read_drive_lengths_bad_name(tmp_path):
    (tmp_path / "d.txt").write_text("a/b/c 5\n")
    with pytest.raises(CorruptFileError, match="line 1: 'a/b/c' is not a drive or sequence name"):
        read_drive_lengths(tmp_path / "d.txt")


def test_shipped_raw_drive_lengths_plan():
    """data/kitti_raw_drive_lengths.txt: the 61 raw drives of the depth literature (42,382 frames,
    self-mono-sf's kitti_raw_all_imgs.txt plus each drive's last frame) and the raw row of the
    README's sample-count table."""
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "data" / "kitti_raw_drive_lengths.txt"
    lengths = read_drive_lengths(path)
    assert len(lengths) == 61 and sum(map(len, lengths.values())) == 42382
    assert sum(len(v) - 1 for v in lengths.values()) == 42321  # lines in kitti_raw_all_imgs.txt
    c = plan_from_file(load_pipeline("raw"), path)
    assert (c["excluded"]["sequences"], c["excluded"]["frames"]) == (29, 12223)
    assert (c["sequences_read"], c["frames_read"], c["lost_at_ends"]) == (32, 30159, 64)
    assert (c["triplets"], c["train"]["triplets"], c["val"]["triplets"]) == (30095, 29966, 129)
    assert c["val"]["groups"] == 1
