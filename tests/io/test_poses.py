"""Poses, raw timestamps and odometry times: round trips, real files, malformed lines."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kitti_prep.errors import CorruptFileError, DataLayoutError, KittiPrepError, ShapeError
from kitti_prep.geometry import make_transform, matrix_from_euler
from kitti_prep.io.poses import (
    read_poses,
    read_times,
    read_timestamps,
    write_poses,
    write_times,
    write_timestamps,
)

DRIVE = "kitti_raw/2011_09_26/2011_09_26_drive_0001_sync"
_fuzz = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _random_poses(n, seed=0):
    rng = np.random.default_rng(seed)
    return np.stack([make_transform(matrix_from_euler(rng.normal(size=3)), rng.normal(size=3) * 100) for _ in range(n)])


def test_poses_round_trip_exact(tmp_path):
    poses = _random_poses(7)
    write_poses(tmp_path / "p.txt", poses)
    np.testing.assert_array_equal(read_poses(tmp_path / "p.txt"), poses)


def test_write_poses_accepts_3x4(tmp_path):
    poses = _random_poses(3)
    write_poses(tmp_path / "p.txt", poses[:, :3, :])
    np.testing.assert_array_equal(read_poses(tmp_path / "p.txt"), poses)


def test_read_poses_real_seq06(shared_data):
    poses = read_poses(shared_data / "kitti_odometry/poses/06.txt")
    assert poses.shape == (51, 4, 4) and poses.dtype == np.float64
    np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-9)
    np.testing.assert_array_equal(poses[:, 3], np.tile([0, 0, 0, 1.0], (51, 1)))
    assert poses[1, 2, 3] == pytest.approx(1.198998)  # forward (z) motion of cam0 at frame 1


def test_read_poses_empty_file(tmp_path):
    (tmp_path / "p.txt").write_text("")
    assert read_poses(tmp_path / "p.txt").shape == (0, 4, 4)


def test_read_poses_trailing_blank_lines_ok(tmp_path):
    (tmp_path / "p.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n\n  \n")
    assert read_poses(tmp_path / "p.txt").shape == (1, 4, 4)


def test_read_poses_missing(tmp_path):
    with pytest.raises(DataLayoutError, match="pose file .*06.txt does not exist"):
        read_poses(tmp_path / "06.txt")


def test_read_poses_wrong_column_count(tmp_path):
    (tmp_path / "p.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n" + "0 " * 13 + "\n")
    with pytest.raises(CorruptFileError, match=r"p.txt line 2 has 13 numbers, expected 12"):
        read_poses(tmp_path / "p.txt")


def test_read_poses_not_a_number(tmp_path):
    (tmp_path / "p.txt").write_text("1 0 0 0 0 1 0 x 0 0 1 0\n")
    with pytest.raises(CorruptFileError, match="p.txt line 1 holds something that is not a number"):
        read_poses(tmp_path / "p.txt")


def test_read_poses_nan(tmp_path):
    (tmp_path / "p.txt").write_text("1 0 0 0\n".replace("\n", " ") * 2 + "1 0 nan 0\n")
    with pytest.raises(CorruptFileError, match="p.txt line 1 holds NaN or infinite values"):
        read_poses(tmp_path / "p.txt")


def test_read_poses_blank_line_inside(tmp_path):
    row = " ".join(["1", "0", "0", "0"] * 3)
    (tmp_path / "p.txt").write_text(f"{row}\n\n{row}\n")
    with pytest.raises(CorruptFileError, match="p.txt line 2 is empty"):
        read_poses(tmp_path / "p.txt")


@pytest.mark.parametrize(
    "poses, match",
    [
        (np.zeros((2, 4, 3)), r"shape \(N, 4, 4\) or \(N, 3, 4\)"),
        (np.zeros((2, 4, 4)), "last row of every pose"),
        (np.full((1, 3, 4), np.nan), "NaN or infinite"),
    ],
)
def test_write_poses_rejects(tmp_path, poses, match):
    with pytest.raises(ShapeError, match=match):
        write_poses(tmp_path / "p.txt", poses)


@_fuzz
@given(data=st.binary(max_size=400))
def test_read_poses_random_bytes_parse_or_raise_kitti_error(tmp_path, data):
    (tmp_path / "p.txt").write_bytes(data)
    try:
        poses = read_poses(tmp_path / "p.txt")
    except KittiPrepError:
        return
    assert poses.ndim == 3 and poses.shape[1:] == (4, 4) and np.isfinite(poses).all()


@_fuzz
@given(rows=st.lists(st.lists(st.floats(width=64), min_size=11, max_size=13), max_size=4))
def test_read_poses_random_numbers_parse_or_raise_kitti_error(tmp_path, rows):
    (tmp_path / "p.txt").write_text("".join(" ".join(map(repr, r)) + "\n" for r in rows))
    try:
        poses = read_poses(tmp_path / "p.txt")
    except KittiPrepError:
        return
    assert len(poses) == len(rows)
    for pose, row in zip(poses, rows):
        np.testing.assert_array_equal(pose[:3].ravel(), row)


def test_read_timestamps_real_image_02_keeps_nanoseconds(shared_data):
    path = shared_data / DRIVE / "image_02/timestamps.txt"
    ns = read_timestamps(path)
    assert ns.dtype == np.int64 and ns.shape == (108,)
    assert str(np.datetime64(int(ns[0]), "ns")) == "2011-09-26T13:02:25.961661696"
    first = path.read_text().splitlines()[1]
    assert first == "2011-09-26 13:02:26.064785152"
    assert ns[1] - ns[0] == 103_123_456  # 26.064785152 - 25.961661696, to the nanosecond
    gaps = np.diff(ns) / 1e9
    assert ((gaps > 0.1) & (gaps < 0.105)).all()  # 10 Hz capture


@pytest.mark.parametrize("sensor", ["image_00", "image_01", "image_03", "oxts", "velodyne_points"])
def test_read_timestamps_real_other_sensors(shared_data, sensor):
    ns = read_timestamps(shared_data / DRIVE / sensor / "timestamps.txt")
    assert ns.shape == (108,) and (np.diff(ns) > 0).all()


def test_timestamps_round_trip_real_file(shared_data, tmp_path):
    path = shared_data / DRIVE / "oxts/timestamps.txt"
    ns = read_timestamps(path)
    write_timestamps(tmp_path / "t.txt", ns)
    assert (tmp_path / "t.txt").read_text() == path.read_text()
    np.testing.assert_array_equal(read_timestamps(tmp_path / "t.txt"), ns)


def test_read_timestamps_short_fraction_is_padded(tmp_path):
    (tmp_path / "t.txt").write_text("1970-01-01 00:00:01.5\n1970-01-01 00:00:02\n")
    assert read_timestamps(tmp_path / "t.txt").tolist() == [1_500_000_000, 2_000_000_000]


def test_read_timestamps_backwards(tmp_path):
    (tmp_path / "t.txt").write_text("2011-09-26 13:02:25.9\n2011-09-26 13:02:26.0\n2011-09-26 13:02:25.0\n")
    with pytest.raises(CorruptFileError, match=r"t.txt line 3 goes back in time \(earlier than line 2\)"):
        read_timestamps(tmp_path / "t.txt")


@pytest.mark.parametrize(
    "line, match",
    [
        ("2011-09-26 13:02:25.1234567890", "is not 'YYYY-MM-DD HH:MM:SS.fffffffff'"),
        ("26/09/2011 13:02:25", "is not 'YYYY-MM-DD"),
        ("2011-13-26 13:02:25.0", "line 1: month must be in 1..12"),
        ("2011-09-26 25:02:25.0", "line 1: hour must be in 0..23"),
    ],
)
def test_read_timestamps_malformed(tmp_path, line, match):
    (tmp_path / "t.txt").write_text(line + "\n")
    with pytest.raises(CorruptFileError, match=match):
        read_timestamps(tmp_path / "t.txt")


def test_read_timestamps_missing(tmp_path):
    with pytest.raises(DataLayoutError, match="timestamp file .*timestamps.txt does not exist"):
        read_timestamps(tmp_path / "timestamps.txt")


@pytest.mark.parametrize(
    "ns, match",
    [
        (np.array([1.0]), "1-D integer array"),
        (np.array([[1]]), "1-D integer array"),
        (np.array([5, 4]), "non-decreasing"),
        (np.array([-1]), "non-negative"),
    ],
)
def test_write_timestamps_rejects(tmp_path, ns, match):
    with pytest.raises(ShapeError, match=match):
        write_timestamps(tmp_path / "t.txt", ns)


@_fuzz
@given(ns=st.lists(st.integers(0, 4_000_000_000 * 10**9), max_size=5).map(sorted))
def test_timestamps_round_trip_any_ns(tmp_path, ns):
    write_timestamps(tmp_path / "t.txt", np.array(ns, np.int64))
    assert read_timestamps(tmp_path / "t.txt").tolist() == ns


@_fuzz
@given(text=st.text(alphabet="0123456789-:. T\nx", max_size=120))
def test_read_timestamps_random_text_parse_or_raise_kitti_error(tmp_path, text):
    (tmp_path / "t.txt").write_text(text)
    try:
        ns = read_timestamps(tmp_path / "t.txt")
    except KittiPrepError:
        return
    assert ns.dtype == np.int64 and (np.diff(ns) >= 0).all()


@_fuzz
@given(data=st.binary(max_size=200))
def test_read_times_and_timestamps_random_bytes_parse_or_raise_kitti_error(tmp_path, data):
    (tmp_path / "t.txt").write_bytes(data)
    for reader in (read_times, read_timestamps):
        try:
            values = reader(tmp_path / "t.txt")
        except KittiPrepError:
            continue
        assert values.ndim == 1 and (np.diff(values) >= 0).all()


def test_times_round_trip(tmp_path):
    seconds = np.cumsum(np.random.default_rng(0).uniform(0.09, 0.11, 20)) - 0.1
    write_times(tmp_path / "times.txt", seconds)
    np.testing.assert_array_equal(read_times(tmp_path / "times.txt"), seconds)


def test_read_times_kitti_format(tmp_path):
    (tmp_path / "times.txt").write_text("0.000000e+00\n1.037359e-01\n2.073381e-01\n")
    assert read_times(tmp_path / "times.txt").tolist() == [0.0, 0.1037359, 0.2073381]


@pytest.mark.parametrize(
    "text, match",
    [
        ("0.0\n0.1 0.2\n", "times.txt line 2 has 2 numbers, expected 1"),
        ("0.0\nabc\n", "times.txt line 2 holds something that is not a number"),
        ("nan\n", "times.txt line 1 holds NaN"),
        ("0.0\n0.2\n0.1\n", "times.txt line 3 goes back in time"),
        ("0.0\n\n0.1\n", "times.txt line 2 is empty"),
    ],
)
def test_read_times_malformed(tmp_path, text, match):
    (tmp_path / "times.txt").write_text(text)
    with pytest.raises(CorruptFileError, match=match):
        read_times(tmp_path / "times.txt")


@pytest.mark.parametrize("seconds", [np.zeros((2, 2)), np.array([np.nan]), np.array([1.0, 0.5])])
def test_write_times_rejects(tmp_path, seconds):
    with pytest.raises(ShapeError, match="1-D finite non-decreasing"):
        write_times(tmp_path / "times.txt", seconds)


def test_write_poses_into_a_folder_is_refused_before_writing(tmp_path):
    from kitti_prep.errors import ConfigError

    (tmp_path / "06.txt").mkdir()
    with pytest.raises(ConfigError, match="06.txt: it is a folder"):
        write_poses(tmp_path / "06.txt", _random_poses(2))
    assert [p.name for p in tmp_path.iterdir()] == ["06.txt"]


def test_write_poses_failed_rename_leaves_no_temporary(tmp_path, monkeypatch):
    import os

    def fail(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(OSError):
        write_poses(tmp_path / "06.txt", _random_poses(2))
    assert list(tmp_path.iterdir()) == []


def test_read_poses_rejects_a_scaled_rotation(tmp_path):
    (tmp_path / "p.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n2 0 0 0 0 2 0 0 0 0 2 0\n")
    with pytest.raises(CorruptFileError, match=r"p.txt line 2: the 3x3 part is not a rotation"):
        read_poses(tmp_path / "p.txt")
