"""KITTI odometry reader: colour/grey choice, calib, times, poses of cam 0 and cam 2."""

import numpy as np
import pytest

from kitti_prep.errors import CalibrationError, ConfigError, CorruptFileError, DataLayoutError
from kitti_prep.io import odometry
from kitti_prep.io.poses import read_poses


def test_odometry_real_seq06_grey(shared_data):
    root = shared_data / "kitti_odometry"
    assert odometry.preflight(root) == ["06"]
    (spec,) = odometry.sequences(root)
    assert spec.sequence == spec.group == "06" and spec.grey
    assert [f.index for f in spec.frames] == list(range(51))
    assert spec.calib.fx == pytest.approx(707.0912)
    assert spec.calib.baseline == pytest.approx(0.537151, abs=2e-6)
    assert spec.calib.size == (370, 1226)
    assert spec.frames[7].rel_path == "sequences/06/image_0/000007.png"
    assert spec.frames[7].right_path == str(root / "sequences/06/image_1/000007.png")
    assert all(f.timestamp_ns is None for f in spec.frames)  # no times.txt in the sample
    poses = read_poses(root / "poses/06.txt")
    for frame in spec.frames:
        np.testing.assert_array_equal(frame.pose, poses[frame.index])


def test_odometry_real_seq06_colour_not_there(shared_data):
    with pytest.raises(DataLayoutError, match=r"sequences/06/image_2/ \(data_odometry_color.zip\)"):
        odometry.preflight(shared_data / "kitti_odometry", images="color")


def test_odometry_auto_prefers_colour(odometry_tree):
    root = odometry_tree()
    (spec,) = odometry.sequences(root)
    assert not spec.grey
    assert spec.frames[0].rel_path == "sequences/03/image_2/000000.png"
    assert spec.calib.size == (6, 10) and spec.calib.baseline == pytest.approx(np.hypot(0.53, 0.0004))


def test_odometry_gray_option(odometry_tree):
    (spec,) = odometry.sequences(odometry_tree(), images="gray")
    assert spec.grey and spec.frames[0].rel_path == "sequences/03/image_0/000000.png"
    assert spec.calib.baseline == pytest.approx(0.54)


def test_odometry_auto_falls_back_to_grey(odometry_tree):
    (spec,) = odometry.sequences(odometry_tree(colour=False))
    assert spec.grey


def test_odometry_times_to_ns(odometry_tree):
    (spec,) = odometry.sequences(odometry_tree())
    assert [f.timestamp_ns for f in spec.frames] == [0, 103_600_000, 207_200_000, 310_800_000]


def test_odometry_grey_pose_is_the_pose_row(odometry_tree):
    root = odometry_tree()
    (spec,) = odometry.sequences(root, images="gray")
    rows = read_poses(root / "poses/03.txt")
    for frame in spec.frames:
        np.testing.assert_array_equal(frame.pose, rows[frame.index])


def test_odometry_colour_pose_is_cam2_trajectory(odometry_tree):
    root = odometry_tree()
    (spec,) = odometry.sequences(root)
    rows = read_poses(root / "poses/03.txt")
    t2 = np.array([0.06, -0.0004, 0.0027])  # P2 = K [I | t2] in the fixture
    for frame in spec.frames:
        R, p = rows[frame.index][:3, :3], rows[frame.index][:3, 3]
        # cam 2's centre is -t2 in cam0(i); world = cam2(0) = cam0(0) shifted by t2
        np.testing.assert_allclose(frame.pose[:3, 3], R @ -t2 + p + t2, atol=1e-12)
        np.testing.assert_allclose(frame.pose[:3, :3], R, atol=1e-12)
    np.testing.assert_allclose(spec.frames[0].pose, np.eye(4), atol=1e-12)


def test_odometry_no_poses_no_times(odometry_tree):
    (spec,) = odometry.sequences(odometry_tree(times=False, poses=False))
    assert all(f.pose is None and f.timestamp_ns is None for f in spec.frames)


def test_odometry_filter_and_limits(odometry_tree):
    root = odometry_tree()
    assert [s.sequence for s in odometry.sequences(root, sequences=[3])] == ["03"]
    assert [f.index for f in odometry.sequences(root, max_frames=2)[0].frames] == [0, 1]
    assert len(odometry.sequences(root, max_sequences=1)) == 1
    with pytest.raises(DataLayoutError, match=r"has no sequence 07 \(found: 03\)"):
        odometry.sequences(root, sequences=["07"])


def test_odometry_bad_options(odometry_tree):
    with pytest.raises(ConfigError, match="images must be one of"):
        odometry.sequences(odometry_tree(), images="rgb")
    with pytest.raises(ConfigError, match="max_frames must be a positive integer"):
        odometry.sequences(odometry_tree(), max_frames=True)


def test_odometry_gaps_are_kept(odometry_tree):
    root = odometry_tree()
    for cam in (2, 3):
        (root / f"sequences/03/image_{cam}/000002.png").unlink()
    (spec,) = odometry.sequences(root)
    assert [f.index for f in spec.frames] == [0, 1, 3]


def test_odometry_preflight_names_every_missing_file(odometry_tree):
    root = odometry_tree()
    (root / "sequences/03/image_3/000001.png").unlink()
    (root / "sequences/03/image_2/000003.png").unlink()
    (root / "sequences/03/calib.txt").unlink()
    with pytest.raises(DataLayoutError) as info:
        odometry.sequences(root)
    message = str(info.value)
    assert "3 paths are missing" in message
    for path in ("sequences/03/image_3/000001.png", "sequences/03/image_2/000003.png",
                 "sequences/03/calib.txt (data_odometry_calib.zip)"):
        assert path in message


def test_odometry_preflight_no_sequences_folder(tmp_path):
    with pytest.raises(DataLayoutError, match=r"sequences/ \(data_odometry_gray.zip or data_odometry_color.zip\)"):
        odometry.preflight(tmp_path)


def test_odometry_preflight_dataset_folder_hint(tmp_path):
    (tmp_path / "dataset" / "sequences").mkdir(parents=True)
    with pytest.raises(DataLayoutError, match=r"the archives unpack into dataset/: use .*dataset as the root"):
        odometry.preflight(tmp_path)


def test_odometry_preflight_no_sequence(tmp_path):
    (tmp_path / "sequences" / "abc").mkdir(parents=True)
    with pytest.raises(DataLayoutError, match=r"sequences/NN/ \(no sequence found\)"):
        odometry.preflight(tmp_path)


def test_odometry_preflight_empty_image_folders(odometry_tree):
    root = odometry_tree(frames=0)
    for cam in range(4):
        (root / f"sequences/03/image_{cam}").mkdir(parents=True)
    with pytest.raises(DataLayoutError, match=r"image_2/000000.png \(no frame found\)"):
        odometry.preflight(root)


def test_odometry_preflight_missing_root(tmp_path):
    with pytest.raises(DataLayoutError, match="odometry root .* does not exist"):
        odometry.preflight(tmp_path / "none")


def test_odometry_poses_shorter_than_frames(odometry_tree):
    root = odometry_tree()
    lines = (root / "poses/03.txt").read_text().splitlines()
    (root / "poses/03.txt").write_text("\n".join(lines[:2]) + "\n")
    with pytest.raises(CorruptFileError, match=r"03.txt has 2 poses but the sequence has frame 3 \(line 4 needed\)"):
        odometry.sequences(root)


def test_odometry_times_shorter_than_frames(odometry_tree):
    root = odometry_tree()
    (root / "sequences/03/times.txt").write_text("0.0\n0.1\n")
    with pytest.raises(CorruptFileError, match=r"times.txt has 2 lines but the sequence has frame 3"):
        odometry.sequences(root)


def test_odometry_calib_without_colour_lines(odometry_tree):
    root = odometry_tree()
    (root / "sequences/03/calib.txt").write_text("P0: " + "1 " * 12 + "\n")
    with pytest.raises(CalibrationError, match=r"calib.txt has no P2 line \(needed for the left camera\)"):
        odometry.sequences(root)


def test_odometry_corrupt_first_image(odometry_tree):
    root = odometry_tree()
    (root / "sequences/03/image_2/000000.png").write_bytes(b"not a png at all, sorry")
    with pytest.raises(CorruptFileError, match="000000.png is not a readable PNG"):
        odometry.sequences(root)
