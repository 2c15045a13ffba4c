"""Images: RGB/grey round trips, channel order, atomic writes, missing and corrupt files."""

import cv2
import numpy as np
import pytest

from kitti_prep.errors import CorruptFileError, DataLayoutError, ShapeError
from kitti_prep.io.images import (
    png_size,
    read_gray,
    read_png_unchanged,
    read_rgb,
    write_png,
    write_png_unchanged,
)


def _rgb(h=7, w=11, seed=0):
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


def test_write_png_read_rgb_round_trip(tmp_path):
    image = _rgb()
    write_png(tmp_path / "a.png", image)
    np.testing.assert_array_equal(read_rgb(tmp_path / "a.png"), image)


def test_write_png_stores_rgb_as_png_rgb(tmp_path):
    image = np.zeros((2, 3, 3), np.uint8)
    image[..., 0] = 200  # red
    write_png(tmp_path / "red.png", image)
    bgr = cv2.imread(str(tmp_path / "red.png"), cv2.IMREAD_UNCHANGED)
    assert bgr[0, 0].tolist() == [0, 0, 200]  # OpenCV sees BGR: red in the last channel


def test_read_rgb_expands_grey_to_three_channels(tmp_path):
    grey = _rgb()[..., 0]
    write_png(tmp_path / "g.png", grey)
    rgb = read_rgb(tmp_path / "g.png")
    assert rgb.shape == grey.shape + (3,)
    for c in range(3):
        np.testing.assert_array_equal(rgb[..., c], grey)


def test_read_rgb_drops_alpha(tmp_path):
    image = _rgb()
    bgra = np.dstack([image[..., ::-1], np.full(image.shape[:2], 9, np.uint8)])
    write_png_unchanged(tmp_path / "a.png", bgra)
    np.testing.assert_array_equal(read_rgb(tmp_path / "a.png"), image)


def test_read_gray_round_trip_and_colour_conversion(tmp_path):
    grey = _rgb()[..., 1]
    write_png(tmp_path / "g.png", grey)
    np.testing.assert_array_equal(read_gray(tmp_path / "g.png"), grey)
    image = _rgb(seed=3)
    write_png(tmp_path / "c.png", image)
    np.testing.assert_array_equal(read_gray(tmp_path / "c.png"), cv2.cvtColor(image, cv2.COLOR_RGB2GRAY))


def test_read_gray_drops_alpha(tmp_path):
    bgra = np.dstack([_rgb()[..., ::-1], np.zeros((7, 11), np.uint8)])
    write_png_unchanged(tmp_path / "a.png", bgra)
    assert read_gray(tmp_path / "a.png").shape == (7, 11)


def test_write_png_keeps_16_bit_grey(tmp_path):
    grey = np.arange(12, dtype=np.uint16).reshape(3, 4) * 5000
    write_png(tmp_path / "g16.png", grey)
    out = read_png_unchanged(tmp_path / "g16.png")
    assert out.dtype == np.uint16
    np.testing.assert_array_equal(out, grey)


def test_write_png_creates_parents_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "x" / "y" / "a.png"
    write_png(target, _rgb())
    write_png(target, _rgb(seed=1))  # overwrite in place
    assert sorted(p.name for p in target.parent.iterdir()) == ["a.png"]
    np.testing.assert_array_equal(read_rgb(target), _rgb(seed=1))


def test_read_rgb_missing_file_names_it(tmp_path):
    with pytest.raises(DataLayoutError, match="nope.png does not exist"):
        read_rgb(tmp_path / "nope.png")


def test_read_rgb_folder_instead_of_file(tmp_path):
    (tmp_path / "d.png").mkdir()
    with pytest.raises(DataLayoutError, match="d.png is a folder"):
        read_rgb(tmp_path / "d.png")


def test_read_rgb_zero_byte_file_is_corrupt(tmp_path):
    (tmp_path / "z.png").write_bytes(b"")
    with pytest.raises(CorruptFileError, match=r"z.png is not a readable PNG \(truncated or corrupt\)"):
        read_rgb(tmp_path / "z.png")


def test_read_rgb_truncated_png_is_corrupt(tmp_path):
    write_png(tmp_path / "a.png", _rgb(50, 60))
    data = (tmp_path / "a.png").read_bytes()
    (tmp_path / "t.png").write_bytes(data[: len(data) // 2])
    with pytest.raises(CorruptFileError, match="t.png is not a readable PNG"):
        read_rgb(tmp_path / "t.png")


def test_read_rgb_flipped_byte_in_image_data_is_corrupt(tmp_path):
    write_png(tmp_path / "a.png", _rgb(50, 60))
    data = bytearray((tmp_path / "a.png").read_bytes())
    start = data.index(b"IDAT") + 20
    data[start] ^= 0xFF
    (tmp_path / "f.png").write_bytes(bytes(data))
    with pytest.raises(CorruptFileError, match="f.png is not a readable PNG"):
        read_rgb(tmp_path / "f.png")


def test_read_rgb_not_a_png_is_corrupt(tmp_path):
    (tmp_path / "j.png").write_bytes(b"\xff\xd8\xff\xe0 this is a jpeg header" * 10)
    with pytest.raises(CorruptFileError, match="j.png is not a readable PNG"):
        read_rgb(tmp_path / "j.png")


def test_read_rgb_rejects_16_bit(tmp_path):
    write_png_unchanged(tmp_path / "d.png", np.ones((4, 4, 3), np.uint16))
    with pytest.raises(CorruptFileError, match="d.png is a 16-bit PNG; expected an 8-bit camera image"):
        read_rgb(tmp_path / "d.png")
    with pytest.raises(CorruptFileError, match="16-bit"):
        read_gray(tmp_path / "d.png")


def test_png_size_reads_header(tmp_path):
    write_png(tmp_path / "a.png", _rgb(13, 17))
    assert png_size(tmp_path / "a.png") == (13, 17)


def test_png_size_errors(tmp_path):
    with pytest.raises(DataLayoutError, match="no.png does not exist"):
        png_size(tmp_path / "no.png")
    (tmp_path / "short.png").write_bytes(b"\x89PNG")
    with pytest.raises(CorruptFileError, match="short.png is not a readable PNG"):
        png_size(tmp_path / "short.png")


@pytest.mark.parametrize(
    "array, match",
    [
        (np.zeros((4, 4, 3), np.float32), "expected RGB"),
        (np.zeros((4, 4, 2), np.uint8), "expected RGB"),
        (np.zeros((4,), np.uint8), "expected RGB"),
    ],
)
def test_write_png_rejects_bad_arrays(tmp_path, array, match):
    with pytest.raises(ShapeError, match=match):
        write_png(tmp_path / "bad.png", array)


@pytest.mark.parametrize(
    "array, match",
    [
        (np.zeros((4, 4), np.float32), "uint8 or uint16"),
        (np.zeros((4, 4, 5), np.uint8), r"expected shape \(H, W\)"),
        (np.zeros((0, 4), np.uint8), "empty image"),
    ],
)
def test_write_png_unchanged_rejects_bad_arrays(tmp_path, array, match):
    with pytest.raises(ShapeError, match=match):
        write_png_unchanged(tmp_path / "bad.png", array)
    assert not list(tmp_path.iterdir())


def test_read_rgb_real_scene_flow_image(shared_data):
    path = shared_data / "kitti_scene_flow_2015/training/image_2/000046_10.png"
    rgb = read_rgb(path)
    assert rgb.shape == (375, 1242, 3) and rgb.dtype == np.uint8
    np.testing.assert_array_equal(rgb, cv2.imread(str(path), cv2.IMREAD_COLOR)[..., ::-1])


def test_read_gray_real_odometry_image(shared_data):
    grey = read_gray(shared_data / "kitti_odometry/sequences/06/image_0/000000.png")
    assert grey.shape == (370, 1226) and grey.dtype == np.uint8


def test_write_png_into_a_folder_is_refused_before_writing(tmp_path):
    from kitti_prep.errors import ConfigError

    (tmp_path / "taken.png").mkdir()  # a folder where the file should go
    with pytest.raises(ConfigError, match="taken.png: it is a folder"):
        write_png(tmp_path / "taken.png", _rgb())
    assert [p.name for p in tmp_path.iterdir()] == ["taken.png"]


def test_write_png_failed_rename_leaves_no_temporary(tmp_path, monkeypatch):
    import os

    def fail(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(OSError):
        write_png(tmp_path / "a.png", _rgb())
    assert list(tmp_path.iterdir()) == []
