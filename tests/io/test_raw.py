"""KITTI raw reader: drives, gaps, timestamps, oxts poses, the scene flow 2015 exclusion."""

import numpy as np
import pykitti
import pytest

from kitti_prep.errors import CalibrationError, CorruptFileError, DataLayoutError
from kitti_prep.io import raw
from kitti_prep.io.calib import camera_translation, read_calib_file

DRIVE = "2011_09_26_drive_0001_sync"
FLOW_DRIVE = "2011_09_26_drive_0005_sync"


def test_flow2015_drives_are_the_29_of_train_mapping():
    assert len(raw.FLOW2015_DRIVES) == len(set(raw.FLOW2015_DRIVES)) == 29
    assert sum(d.startswith("2011_09_26") for d in raw.FLOW2015_DRIVES) == 25
    assert {"2011_09_26_drive_0009", "2011_09_28_drive_0002", "2011_09_29_drive_0071",
            "2011_10_03_drive_0047"} <= set(raw.FLOW2015_DRIVES)


def test_raw_sequences_excludes_flow2015_drive_and_keeps_gaps(raw_tree):
    root = raw_tree()
    specs = raw.sequences(root)
    assert [s.sequence for s in specs] == [DRIVE]
    spec = specs[0]
    assert spec.group == DRIVE and not spec.grey and spec.triplet_centres is None
    assert [f.index for f in spec.frames] == [0, 1, 2, 4, 5]  # frame 3 is a gap
    f4 = spec.frames[3]
    assert f4.rel_path == f"2011_09_26/{DRIVE}/image_02/data/0000000004.png"
    assert f4.right_path == str(root / "2011_09_26" / DRIVE / "image_03/data/0000000004.png")
    assert f4.timestamp_ns == 1317042145961661696 + 4 * 103_000_000
    assert spec.calib.fx == pytest.approx(721.5377) and spec.calib.baseline == pytest.approx(0.532719, abs=2e-6)


def test_raw_sequences_include_flow2015_when_asked(raw_tree):
    specs = raw.sequences(raw_tree(), exclude_flow2015=False)
    assert [s.sequence for s in specs] == [DRIVE, FLOW_DRIVE]


def test_raw_filter_accepts_names_without_sync(raw_tree):
    root = raw_tree()
    assert [s.sequence for s in raw.sequences(root, sequences=["2011_09_26_drive_0001"])] == [DRIVE]


def test_raw_only_excluded_drives_selected(raw_tree):
    root = raw_tree()
    with pytest.raises(DataLayoutError, match=r"every selected drive \(1\) is one of the scene flow 2015 drives"):
        raw.sequences(root, sequences=[FLOW_DRIVE])
    with pytest.raises(DataLayoutError, match="set exclude_flow2015 = false"):
        raw.preflight(root, sequences=[FLOW_DRIVE])
    assert raw.leakage_report(root, sequences=[FLOW_DRIVE])["excluded_drives"] == {FLOW_DRIVE: 3}


def test_raw_max_frames_and_sequences(raw_tree):
    root = raw_tree()
    assert [f.index for f in raw.sequences(root, max_frames=2)[0].frames] == [0, 1]
    assert len(raw.sequences(root, exclude_flow2015=False, max_sequences=1)) == 1


def test_raw_unknown_drive(raw_tree):
    with pytest.raises(DataLayoutError, match=r"raw tree under .* has no sequence 2011_09_26_drive_0042_sync"):
        raw.sequences(raw_tree(), sequences=["2011_09_26_drive_0042"])


def test_raw_poses_match_pykitti_up_to_the_exact_cam2_offset(raw_tree):
    root = raw_tree()
    spec = raw.sequences(root)[0]
    data = pykitti.raw(str(root), "2011_09_26", "0001", frames=[0, 1, 2, 4, 5])
    cam = read_calib_file(root / "2011_09_26/calib_cam_to_cam.txt")
    P2 = cam["P_rect_02"].reshape(3, 4)
    # pykitti's T_cam2 keeps only x = P[0,3]/fx of t_2; put the exact t_2 in its place
    fix = np.eye(4)
    fix[:3, 3] = camera_translation(P2) - [P2[0, 3] / P2[0, 0], 0, 0]
    for frame, oxts in zip(spec.frames, data.oxts):
        expected = oxts.T_w_imu @ np.linalg.inv(fix @ data.calib.T_cam2_imu)
        np.testing.assert_allclose(frame.pose, expected, atol=1e-9)
    # frames 1 m apart northwards: cam2 moves about 1.1 m per frame number in the world (y north)
    steps = np.diff([f.pose[1, 3] for f in spec.frames])
    np.testing.assert_allclose(steps / np.diff([f.index for f in spec.frames]), 1.11, atol=0.01)


def test_raw_pose_none_without_oxts_or_rigid_calibration(raw_tree):
    assert all(f.pose is None for f in raw.sequences(raw_tree(oxts=False))[0].frames)


def test_raw_pose_none_without_rigid_calibration(raw_tree):
    assert all(f.pose is None for f in raw.sequences(raw_tree(pose_calib=False))[0].frames)


def test_raw_poses_can_be_switched_off(raw_tree):
    assert all(f.pose is None for f in raw.sequences(raw_tree(), poses=False)[0].frames)


def test_raw_corrupt_oxts_packet(raw_tree):
    root = raw_tree()
    (root / "2011_09_26" / DRIVE / "oxts/data/0000000002.txt").write_text("1 2 3\n")
    with pytest.raises(CorruptFileError, match=r"0000000002.txt has 3 values, expected 30"):
        raw.sequences(root)


@pytest.mark.parametrize(
    "text, match",
    [("", "has 0 lines, expected one packet"), ("1 " * 30 + "\n" + "1 " * 30, "has 2 lines"),
     ("1 " * 29 + "x\n", "not a number"), ("nan " * 30, "NaN")],
)
def test_raw_oxts_packet_errors(raw_tree, text, match):
    root = raw_tree()
    (root / "2011_09_26" / DRIVE / "oxts/data/0000000000.txt").write_text(text)
    with pytest.raises(CorruptFileError, match=match):
        raw.oxts_poses(root / "2011_09_26" / DRIVE)


def test_raw_oxts_poses_missing_rigid_calibration(raw_tree):
    root = raw_tree()
    (root / "2011_09_26/calib_velo_to_cam.txt").unlink()
    with pytest.raises(DataLayoutError, match="calibration file .*calib_velo_to_cam.txt does not exist"):
        raw.oxts_poses(root / "2011_09_26" / DRIVE)


def test_raw_rigid_calibration_without_T(raw_tree):
    root = raw_tree()
    (root / "2011_09_26/calib_imu_to_velo.txt").write_text("R: 1 0 0 0 1 0 0 0 1\n")
    with pytest.raises(CalibrationError, match=r"calib_imu_to_velo.txt has no T line"):
        raw.sequences(root)


def test_raw_oxts_poses_subset_and_empty(raw_tree):
    drive = raw_tree(oxts=True) / "2011_09_26" / DRIVE
    assert sorted(raw.oxts_poses(drive, [1, 4, 99])) == [1, 4]
    assert raw.oxts_poses(drive, []) == {}


def test_raw_timestamps_shorter_than_frames(raw_tree):
    with pytest.raises(CorruptFileError, match=r"timestamps.txt has 4 lines but the drive has frame 5 \(line 6 needed\)"):
        raw.sequences(raw_tree(stamps=4))


def test_raw_preflight_lists_all_missing(raw_tree):
    root = raw_tree()
    d = root / "2011_09_26" / DRIVE
    (d / "image_03/data/0000000001.png").unlink()
    (d / "image_02/data/0000000005.png").unlink()
    (d / "image_02/timestamps.txt").unlink()
    (root / "2011_09_26/calib_cam_to_cam.txt").unlink()
    with pytest.raises(DataLayoutError) as info:
        raw.preflight(root)
    message = str(info.value)
    assert "4 paths are missing" in message
    assert "2011_09_26/calib_cam_to_cam.txt (2011_09_26_calib.zip)" in message
    assert f"{DRIVE}/image_03/data/0000000001.png" in message
    assert f"{DRIVE}/image_02/data/0000000005.png" in message
    assert f"{DRIVE}/image_02/timestamps.txt ({DRIVE}.zip)" in message


def test_raw_preflight_empty_image_folders(raw_tree):
    root = raw_tree(frames=())
    with pytest.raises(DataLayoutError, match=r"image_02/data/0000000000.png \(no frame found\)"):
        raw.preflight(root)


def test_raw_preflight_checks_excluded_drives_only_when_included(raw_tree):
    root = raw_tree()
    (root / "2011_09_26" / FLOW_DRIVE / "image_03/data/0000000000.png").unlink()
    assert raw.preflight(root) == [DRIVE]
    with pytest.raises(DataLayoutError, match=f"{FLOW_DRIVE}/image_03/data/0000000000.png"):
        raw.preflight(root, exclude_flow2015=False)


def test_raw_preflight_no_drive(tmp_path):
    (tmp_path / "2011_09_26" / "not_a_drive").mkdir(parents=True)
    with pytest.raises(DataLayoutError, match=r"<date>/<date>_drive_NNNN_sync/ \(no drive found\)"):
        raw.preflight(tmp_path)


def test_raw_preflight_date_folder_as_root_hint(raw_tree):
    root = raw_tree() / "2011_09_26"
    with pytest.raises(DataLayoutError, match=r"2011_09_26 is a date folder: use its parent .*raw as the root"):
        raw.preflight(root)


def test_raw_preflight_missing_root(tmp_path):
    with pytest.raises(DataLayoutError, match="raw root .* does not exist"):
        raw.sequences(tmp_path / "missing")


def test_raw_preflight_real_shared_drive_has_no_images(shared_data):
    # the shared sample of drive 0001 has timestamps, calibration and oxts but no images
    with pytest.raises(DataLayoutError, match=r"2 paths are missing: .*image_02/data/ .*image_03/data/"):
        raw.preflight(shared_data / "kitti_raw")


def test_raw_oxts_poses_real_packet_matches_pykitti(shared_data):
    data = pykitti.raw(str(shared_data / "kitti_raw"), "2011_09_26", "0001")
    poses = raw.oxts_poses(shared_data / "kitti_raw/2011_09_26" / DRIVE)
    assert list(poses) == [0]
    pykitti_pose = data.oxts[0].T_w_imu @ np.linalg.inv(data.calib.T_cam2_imu)
    np.testing.assert_allclose(poses[0][:3, :3], pykitti_pose[:3, :3], atol=1e-12)
    # translations differ only by the part of t_2 that pykitti drops (about 3.6 mm)
    assert np.linalg.norm(poses[0][:3, 3] - pykitti_pose[:3, 3]) == pytest.approx(0.0036, abs=3e-4)


def test_leakage_report(raw_tree):
    report = raw.leakage_report(raw_tree())
    assert report == {
        "flow2015_drives": 29,
        "excluded_drives": {FLOW_DRIVE: 3},
        "excluded_frames": 3,
        "kept_drives": 1,
        "kept_frames": 5,
    }


def test_leakage_report_with_filter(raw_tree):
    report = raw.leakage_report(raw_tree(), sequences=[DRIVE])
    assert report["excluded_drives"] == {} and report["kept_frames"] == 5
