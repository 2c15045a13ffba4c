"""Bad inputs through the command line: a fatal one is one line naming the file (exit 2); a
frame-level one is a recorded skip (named in manifest.json) and the build goes on (exit 0)."""

from __future__ import annotations

import numpy as np
import pytest

from .reliability_helpers import make_raw_tree, write_masks
from ..fake_kitti import make_odometry_tree
from kitti_prep.cli import main
from kitti_prep.io.images import write_png
from kitti_prep.shards import Manifest, ShardDataset

DRIVE = "2011_09_26_drive_0001_sync"


@pytest.fixture
def raw_tree(tmp_path):
    return make_raw_tree(tmp_path / "raw", frames=6)


def _frame(root, cam, i):
    return root / "2011_09_26" / DRIVE / cam / "data" / f"{i:010d}.png"


def _build(root, out, *extra, split="raw"):
    return main(["build", "--split", split, "--root", str(root), "--out", str(out),
                 "--egomotion", "none", "-q", *extra])


def _fatal(capsys, code, *names):
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1, err
    assert err[0].startswith("kitti-prep: error: ")
    for name in names:
        assert name in err[0], err[0]
    return err[0]


def _skips(out):
    manifest = Manifest.read(out)
    return ({f["key"]: f["reason"] for f in manifest.skipped_frames},
            {t["key"]: t["reason"] for t in manifest.skipped_triplets})


def _key(i):
    return f"{DRIVE}/{i:010d}"


# ------------------------------------------------------------------ recorded skips (exit 0)
def test_bad_input_truncated_png_is_a_recorded_skip(raw_tree, tmp_path):
    bad = _frame(raw_tree, "image_02", 3)
    bad.write_bytes(bad.read_bytes()[:200])
    assert _build(raw_tree, tmp_path / "out") == 0
    frames, triplets = _skips(tmp_path / "out")
    assert list(frames) == [_key(3)] and str(bad) in frames[_key(3)]
    assert "not a readable PNG" in frames[_key(3)]
    with ShardDataset(tmp_path / "out") as ds:
        assert [ds[i]["key"] for i in range(len(ds))] == [_key(1)]  # 2, 3, 4 need frame 3


def test_bad_input_zero_byte_png_is_a_recorded_skip(raw_tree, tmp_path):
    bad = _frame(raw_tree, "image_03", 2)
    bad.write_bytes(b"")
    assert _build(raw_tree, tmp_path / "out") == 0
    frames, _ = _skips(tmp_path / "out")
    assert list(frames) == [_key(2)] and str(bad) in frames[_key(2)]


def test_bad_input_frame_of_another_size_is_a_recorded_skip(raw_tree, tmp_path):
    bad = _frame(raw_tree, "image_02", 4)
    write_png(bad, np.zeros((41, 120, 3), np.uint8))
    assert _build(raw_tree, tmp_path / "out") == 0
    frames, triplets = _skips(tmp_path / "out")
    assert frames == {_key(4): f"image {bad} is 120x41 but its sequence {DRIVE} is 120x40 "
                                "(as its calibration says)"}
    assert Manifest.read(tmp_path / "out").n_triplets == 2


@pytest.mark.parametrize("cam", ["image_02", "image_03"])
def test_bad_input_grey_png_in_a_colour_folder_is_a_recorded_skip(raw_tree, tmp_path, cam):
    bad = _frame(raw_tree, cam, 4)
    write_png(bad, np.full((40, 120), 128, np.uint8))
    assert _build(raw_tree, tmp_path / "out") == 0
    frames, _ = _skips(tmp_path / "out")
    assert frames == {_key(4): f"{bad} is a grey (1-channel) PNG in a colour camera's folder, "
                                "where KITTI's images have 3 channels (RGB); put the colour image "
                                "there"}
    assert Manifest.read(tmp_path / "out").n_triplets == 2


def test_bad_input_grey_odometry_images_stay_grey_frames(tmp_path):
    root = make_odometry_tree(tmp_path / "odo", frames=5)
    assert main(["build", "--split", "odometry", "--root", str(root), "--out",
                 str(tmp_path / "out"), "--egomotion", "gt", "-q"]) == 0
    assert Manifest.read(tmp_path / "out").skipped_frames == []


def test_bad_input_missing_frame_index_is_a_gap_no_triplet_spans(raw_tree, tmp_path):
    for cam in ("image_02", "image_03"):
        _frame(raw_tree, cam, 2).unlink()
    assert _build(raw_tree, tmp_path / "out") == 0
    frames, triplets = _skips(tmp_path / "out")
    assert frames == {}
    with ShardDataset(tmp_path / "out") as ds:
        assert [ds[i]["key"] for i in range(len(ds))] == [_key(4)]
    assert all(f"frame {_key(2)} is missing" in triplets[_key(i)] for i in (1, 3))


def test_bad_input_duplicate_copy_of_a_frame_is_ignored(raw_tree, tmp_path):
    """Numbered files map one-to-one to indices; stray copies do not match and change nothing."""
    assert _build(raw_tree, tmp_path / "clean") == 0
    src = _frame(raw_tree, "image_02", 3)
    for name in ("0000000003 (1).png", "0000000003.png.bak", "000000003.png"):
        (src.parent / name).write_bytes(src.read_bytes())
    out = tmp_path / "dup"
    out.mkdir()
    (out / ".created").write_bytes((tmp_path / "clean" / ".created").read_bytes())
    assert _build(raw_tree, out) == 0
    for name in ["manifest.json"] + [p.name for p in (tmp_path / "clean").glob("shard-*.h5")]:
        assert (out / name).read_bytes() == (tmp_path / "clean" / name).read_bytes()


def test_bad_input_masks_of_another_image_size_are_recorded_and_an_empty_build_fails(
        raw_tree, tmp_path, capsys):
    masks = write_masks(tmp_path / "masks.json", raw_tree, hw=(41, 120))  # images are 40x120
    code = _build(raw_tree, tmp_path / "out", "--masks", str(masks))
    err = capsys.readouterr().err.strip().splitlines()
    errors = [line for line in err if line.startswith("kitti-prep: error: ")]
    assert code == 2 and len(errors) == 1 and err[-1] == errors[0]
    assert "wrote 0 triplets: 6 frame(s) skipped" in errors[0]
    assert "but its masks are 41x120" in errors[0]
    assert sum("warning: skipped frame" in line for line in err) == 6  # -q keeps warnings
    frames, _ = _skips(tmp_path / "out")
    assert len(frames) == 6
    assert all(str(masks) in r and "is 40x120 (HxW) but its masks are 41x120" in r
               for r in frames.values())


# ------------------------------------------------------------------ fatal: one line (exit 2)
def test_bad_input_missing_right_image_names_it(raw_tree, tmp_path, capsys):
    missing = _frame(raw_tree, "image_03", 2)
    missing.unlink()
    _fatal(capsys, _build(raw_tree, tmp_path / "out"), str(raw_tree), "1 path is missing",
           missing.relative_to(raw_tree).as_posix())
    assert not (tmp_path / "out" / "manifest.json").exists()


def test_bad_input_calibration_missing_key_names_file_and_key(raw_tree, tmp_path, capsys):
    calib = raw_tree / "2011_09_26" / "calib_cam_to_cam.txt"
    calib.write_text("".join(line + "\n" for line in calib.read_text().splitlines()
                             if not line.startswith("P_rect_03")))
    _fatal(capsys, _build(raw_tree, tmp_path / "out"), str(calib), "P_rect_03")


def test_bad_input_calibration_nan_names_file(raw_tree, tmp_path, capsys):
    calib = raw_tree / "2011_09_26" / "calib_cam_to_cam.txt"
    lines = calib.read_text().splitlines()
    lines = [("P_rect_02: nan " + " ".join(line.split(":", 1)[1].split()[1:]))
             if line.startswith("P_rect_02") else line for line in lines]
    calib.write_text("\n".join(lines) + "\n")
    _fatal(capsys, _build(raw_tree, tmp_path / "out"), str(calib), "NaN")


def test_bad_input_timestamps_going_backwards_names_file_and_line(raw_tree, tmp_path, capsys):
    stamps = raw_tree / "2011_09_26" / DRIVE / "image_02" / "timestamps.txt"
    lines = stamps.read_text().splitlines()
    lines[3], lines[4] = lines[4], lines[3]
    stamps.write_text("\n".join(lines) + "\n")
    line = _fatal(capsys, _build(raw_tree, tmp_path / "out"), str(stamps), "line 5")
    assert "goes back in time" in line


def test_bad_input_odometry_times_going_backwards_names_file(tmp_path, capsys):
    root = make_odometry_tree(tmp_path / "odo", frames=6)
    times = root / "sequences" / "00" / "times.txt"
    times.write_text("0.0\n0.1\n0.05\n0.3\n0.4\n0.5\n")
    line = _fatal(capsys, _build(root, tmp_path / "out", split="odometry"), str(times), "line 3")
    assert "goes back in time" in line


def test_bad_input_masks_rle_of_wrong_size_names_json_and_image(raw_tree, tmp_path, capsys):
    from kitti_prep.instances.segmentation import encode_mask

    name = "2011_09_26/" + DRIVE + "/image_02/data/0000000002.png"
    masks = write_masks(tmp_path / "masks.json", raw_tree,
                        bad=(name, encode_mask(np.ones((20, 60), bool))))
    _fatal(capsys, _build(raw_tree, tmp_path / "out", "--masks", str(masks)), str(masks), name,
           "20x60")


def test_bad_input_masks_malformed_rle_is_a_recorded_skip(raw_tree, tmp_path):
    name = "2011_09_26/" + DRIVE + "/image_02/data/0000000001.png"
    masks = write_masks(tmp_path / "masks.json", raw_tree,
                        bad=(name, {"size": [40, 120], "counts": "\x7f\x7f!!"}))
    assert _build(raw_tree, tmp_path / "out", "--masks", str(masks)) == 0
    frames, triplets = _skips(tmp_path / "out")
    assert list(frames) == [_key(1)]
    assert str(masks) in frames[_key(1)] and name in frames[_key(1)]
    assert "malformed RLE" in frames[_key(1)]
    assert Manifest.read(tmp_path / "out").n_triplets == 2


def test_bad_input_masks_file_not_json_names_it(raw_tree, tmp_path, capsys):
    masks = tmp_path / "masks.json"
    masks.write_text('{"images": [')
    line = _fatal(capsys, _build(raw_tree, tmp_path / "out", "--masks", str(masks)), str(masks))
    assert "not valid JSON" in line


def test_bad_input_calibration_garbled_number_names_file_and_key(raw_tree, tmp_path, capsys):
    calib = raw_tree / "2011_09_26" / "calib_cam_to_cam.txt"
    lines = [line.replace(":", ": 7.2x1e2", 1) if line.startswith("P_rect_03") else line
             for line in calib.read_text().splitlines()]
    calib.write_text("\n".join(lines) + "\n")
    _fatal(capsys, _build(raw_tree, tmp_path / "out"), str(calib),
           "P_rect_03 holds text that is not numbers")


@pytest.mark.parametrize("damage", ["missing", "folder", "fifo", "dangling link"])
def test_bad_input_scene_flow_frame_10_left_broken_names_it_never_drops_the_scene(
        tmp_path, capsys, damage):
    import os

    from ..fake_kitti import make_flow2015_tree

    root = make_flow2015_tree(tmp_path / "sf", scenes=3)
    path = root / "data_scene_flow" / "training" / "image_2" / "000001_10.png"
    path.unlink()
    if damage == "folder":
        path.mkdir()
    elif damage == "fifo":
        os.mkfifo(path)
    elif damage == "dangling link":
        path.symlink_to(tmp_path / "gone.png")
    _fatal(capsys, _build(root, tmp_path / "out", split="flow2015"), "incomplete",
           "1 path is missing: data_scene_flow/training/image_2/000001_10.png")
    assert not (tmp_path / "out" / "manifest.json").exists()
