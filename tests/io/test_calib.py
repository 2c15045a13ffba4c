"""Calibration: the generic parser, its writer, raw/scene-flow and odometry stereo calibration."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kitti_prep.errors import CalibrationError, ConfigError, CorruptFileError, DataLayoutError, KittiPrepError
from kitti_prep.io.calib import (
    camera_translation,
    odometry_stereo_calib,
    raw_stereo_calib,
    read_calib_file,
    stereo_calib_from_projections,
    write_calib_file,
)
from kitti_prep.io.images import write_png

RAW_CALIB = "kitti_raw/2011_09_26/calib_cam_to_cam.txt"
ODO_CALIB = "kitti_odometry/sequences/06/calib.txt"


def _P(fx=700.0, cx=600.0, cy=180.0, t=(0.0, 0.0, 0.0)):
    K = np.array([[fx, 0, cx], [0, fx, cy], [0, 0, 1.0]])
    return K @ np.hstack([np.eye(3), np.reshape(t, (3, 1))])


def _cam_to_cam(path, drop=(), **override):
    calib = {
        "calib_time": "09-Jan-2012 13:57:47",
        "S_rect_02": [1242.0, 375.0],
        "P_rect_02": _P(t=(0.06, 0.0, 0.0)),
        "S_rect_03": [1242.0, 375.0],
        "P_rect_03": _P(t=(-0.47, 0.0, 0.0)),
    }
    calib.update(override)
    for key in drop:
        del calib[key]
    write_calib_file(path, calib)
    return path


def test_read_calib_file_real_raw_cam_to_cam(shared_data):
    calib = read_calib_file(shared_data / RAW_CALIB)
    assert "calib_time" not in calib  # text, kept out of the numeric dict
    assert calib["P_rect_02"].shape == (12,)
    assert calib["S_rect_02"].tolist() == [1242.0, 375.0]
    assert calib["corner_dist"].tolist() == [0.0995]


def test_read_calib_file_keep_text(shared_data):
    calib = read_calib_file(shared_data / RAW_CALIB, keep_text=True)
    assert calib["calib_time"] == "09-Jan-2012 13:57:47"


def test_read_calib_file_real_tracking_calib(shared_data):
    calib = read_calib_file(shared_data / "kitti_tracking/training/calib/0001.txt")
    assert list(calib) == ["P0", "P1", "P2", "P3", "R0_rect", "Tr_velo_to_cam", "Tr_imu_to_velo"]
    assert calib["R0_rect"].shape == (9,) and calib["P2"].shape == (12,)


def test_read_calib_file_space_separated_key_and_blank_lines(tmp_path):
    (tmp_path / "c.txt").write_text("\nR_rect 1 0 0 0 1 0 0 0 1\n\n  \nTr_velo_cam\t1 2 3\nP0: 1 2\n")
    calib = read_calib_file(tmp_path / "c.txt")
    assert calib["R_rect"].tolist() == np.eye(3).ravel().tolist()
    assert calib["Tr_velo_cam"].tolist() == [1, 2, 3]
    assert calib["P0"].tolist() == [1, 2]


def test_read_calib_file_splits_on_first_colon(tmp_path):
    (tmp_path / "c.txt").write_text("when: 12:30:00\nx: 1\n")
    assert read_calib_file(tmp_path / "c.txt", keep_text=True) == {"when": "12:30:00", "x": np.array([1.0])}


def test_write_calib_file_round_trip_exact(tmp_path):
    rng = np.random.default_rng(0)
    calib = {"P0": rng.normal(size=(3, 4)) * 1e3, "S": np.array([1242.0, 375.0]), "b": 1 / 3}
    write_calib_file(tmp_path / "c.txt", calib)
    out = read_calib_file(tmp_path / "c.txt")
    assert list(out) == ["P0", "S", "b"]
    np.testing.assert_array_equal(out["P0"], calib["P0"].ravel())
    assert out["b"].tolist() == [1 / 3]


def test_read_calib_file_missing(tmp_path):
    with pytest.raises(DataLayoutError, match="calibration file .*none.txt does not exist"):
        read_calib_file(tmp_path / "none.txt")


def test_read_calib_file_not_utf8(tmp_path):
    (tmp_path / "c.txt").write_bytes(b"P0: \xff\xfe 1 2")
    with pytest.raises(CorruptFileError, match="c.txt is not UTF-8 text"):
        read_calib_file(tmp_path / "c.txt")


def test_read_calib_file_nul_bytes(tmp_path):
    (tmp_path / "c.txt").write_bytes(b"P0: 1\0 2")
    with pytest.raises(CorruptFileError, match="not a text file"):
        read_calib_file(tmp_path / "c.txt")


def test_read_calib_file_empty_key(tmp_path):
    (tmp_path / "c.txt").write_text("P0: 1\n: 1 2 3\n")
    with pytest.raises(CorruptFileError, match="c.txt line 2 has no key"):
        read_calib_file(tmp_path / "c.txt")


def test_read_calib_file_repeated_key(tmp_path):
    (tmp_path / "c.txt").write_text("P0: 1\nP0: 2\n")
    with pytest.raises(CorruptFileError, match="c.txt line 2 repeats the key 'P0'"):
        read_calib_file(tmp_path / "c.txt")


@pytest.mark.parametrize("value", ["nan", "inf", "-Infinity"])
def test_read_calib_file_non_finite(tmp_path, value):
    (tmp_path / "c.txt").write_text(f"P0: 1 {value} 3\n")
    with pytest.raises(CalibrationError, match="c.txt line 1: P0 holds NaN or infinite values"):
        read_calib_file(tmp_path / "c.txt")


@pytest.mark.parametrize(
    "calib, match",
    [
        ({"": [1.0]}, "invalid calibration key"),
        ({"a:b": [1.0]}, "invalid calibration key"),
        ({"a b": [1.0]}, "invalid calibration key"),
        ({"P0": [np.nan]}, "P0 holds NaN"),
        ({"t": "two\nlines"}, "spans several lines"),
    ],
)
def test_write_calib_file_rejects(tmp_path, calib, match):
    with pytest.raises(CalibrationError, match=match):
        write_calib_file(tmp_path / "c.txt", calib)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=300))
def test_read_calib_file_random_bytes_parse_or_raise_kitti_error(tmp_path, data):
    (tmp_path / "c.txt").write_bytes(data)
    try:
        calib = read_calib_file(tmp_path / "c.txt", keep_text=True)
    except KittiPrepError:
        return
    for key, value in calib.items():
        assert key and ":" not in key
        assert isinstance(value, str) or (value.dtype == np.float64 and np.isfinite(value).all())


_calib_text = st.lists(
    st.tuples(
        st.sampled_from(["P_rect_02", "P_rect_03", "S_rect_02", "x", ""]),
        st.sampled_from([":", " ", ": ", "\t"]),
        st.lists(st.one_of(st.floats(), st.text(max_size=4)), max_size=14),
    ),
    max_size=5,
).map(lambda rows: "\n".join(k + sep + " ".join(map(str, vals)) for k, sep, vals in rows))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=_calib_text)
def test_raw_stereo_calib_random_text_gives_calib_or_kitti_error(tmp_path, text):
    (tmp_path / "c.txt").write_text(text, encoding="utf-8")
    try:
        calib = raw_stereo_calib(tmp_path / "c.txt")
    except KittiPrepError:
        return
    assert calib.fx > 0 and calib.baseline > 0 and min(calib.size) > 0


def test_raw_stereo_calib_real_2011_09_26(shared_data):
    calib = raw_stereo_calib(shared_data / RAW_CALIB)
    assert calib.fx == pytest.approx(721.5377)
    assert calib.K[0, 2] == pytest.approx(609.5593) and calib.K[1, 2] == pytest.approx(172.8540)
    assert calib.baseline == pytest.approx(0.532719, abs=2e-6)  # exact ||t2 - t3|| (0.5327 m)
    assert calib.size == (375, 1242)


def test_raw_stereo_calib_real_grey_pair(shared_data):
    calib = raw_stereo_calib(shared_data / RAW_CALIB, cams=(0, 1))
    assert calib.baseline == pytest.approx(0.537151, abs=2e-6)
    assert calib.fx == pytest.approx(721.5377)


def test_camera_translation_real_cam2_cam3(shared_data):
    calib = read_calib_file(shared_data / RAW_CALIB)
    t2 = camera_translation(calib["P_rect_02"].reshape(3, 4))
    t3 = camera_translation(calib["P_rect_03"].reshape(3, 4))
    np.testing.assert_allclose(t2, [0.05985, -0.00036, 0.00275], atol=2e-5)
    np.testing.assert_allclose(t3, [-0.47286, 0.00239, 0.00273], atol=2e-5)


def test_camera_translation_rejects_bad_shape():
    with pytest.raises(CalibrationError, match="must be 3x4"):
        camera_translation(np.eye(3))


def test_camera_translation_rejects_singular_K():
    P = np.array([[1.0, 1, 0, 0], [1, 1, 0, 0], [0, 0, 1, 0]])
    with pytest.raises(CalibrationError, match="singular K block"):
        camera_translation(P)
    with pytest.raises(CalibrationError, match="singular K block"):
        stereo_calib_from_projections(P, P, (10, 10))


def test_raw_stereo_calib_synthetic_exact(tmp_path):
    calib = raw_stereo_calib(_cam_to_cam(tmp_path / "calib_cam_to_cam.txt"))
    assert calib.baseline == pytest.approx(0.53, abs=1e-12)
    np.testing.assert_array_equal(calib.K, _P()[:, :3])


def test_raw_stereo_calib_missing_right_camera(tmp_path):
    path = tmp_path / "data_scene_flow_calib/training/calib_cam_to_cam/000042.txt"
    _cam_to_cam(path, drop=("P_rect_03",))
    with pytest.raises(
        CalibrationError,
        match=r"000042.txt has no P_rect_03 line \(needed for the right camera\); "
        r"re-extract data_scene_flow_calib.zip",
    ):
        raw_stereo_calib(path)


def test_raw_stereo_calib_missing_left_camera_names_raw_archive(tmp_path):
    path = _cam_to_cam(tmp_path / "2011_09_26" / "calib_cam_to_cam.txt", drop=("P_rect_02",))
    with pytest.raises(CalibrationError, match=r"no P_rect_02 line \(needed for the left camera\); re-extract 2011_09_26_calib.zip"):
        raw_stereo_calib(path)


def test_raw_stereo_calib_missing_size(tmp_path):
    path = _cam_to_cam(tmp_path / "calib_cam_to_cam.txt", drop=("S_rect_02",))
    with pytest.raises(CalibrationError, match=r"no S_rect_02 line \(needed for the image size\)"):
        raw_stereo_calib(path)


def test_raw_stereo_calib_wrong_value_count(tmp_path):
    path = _cam_to_cam(tmp_path / "calib_cam_to_cam.txt", P_rect_03=[1.0, 2.0, 3.0])
    with pytest.raises(CalibrationError, match=r"P_rect_03 has 3 values, expected 12 \(a 3x4 matrix\)"):
        raw_stereo_calib(path)


def test_raw_stereo_calib_text_value(tmp_path):
    path = _cam_to_cam(tmp_path / "calib_cam_to_cam.txt", P_rect_03="garbage")
    with pytest.raises(CalibrationError, match="P_rect_03 holds text that is not numbers"):
        raw_stereo_calib(path)


def test_raw_stereo_calib_bad_size(tmp_path):
    path = _cam_to_cam(tmp_path / "calib_cam_to_cam.txt", S_rect_02=[1242.5, 0.0])
    with pytest.raises(CalibrationError, match="S_rect_02 must be two positive integers"):
        raw_stereo_calib(path)


def test_raw_stereo_calib_non_positive_fx(tmp_path):
    path = _cam_to_cam(tmp_path / "c.txt", P_rect_02=_P(fx=-700.0), P_rect_03=_P(fx=-700.0, t=(-0.5, 0, 0)))
    with pytest.raises(CalibrationError, match="focal length must be positive"):
        raw_stereo_calib(path)


def test_raw_stereo_calib_swapped_cameras(tmp_path):
    path = _cam_to_cam(tmp_path / "c.txt")
    with pytest.raises(CalibrationError, match="baseline must be positive.*swapped"):
        raw_stereo_calib(path, cams=(3, 2))


def test_raw_stereo_calib_nan_value(tmp_path):
    (tmp_path / "c.txt").write_text("P_rect_02: " + " ".join(["nan"] * 12) + "\n")
    with pytest.raises(CalibrationError, match="P_rect_02 holds NaN"):
        raw_stereo_calib(tmp_path / "c.txt")


def test_raw_stereo_calib_different_intrinsics(tmp_path):
    path = _cam_to_cam(tmp_path / "c.txt", P_rect_03=_P(fx=800.0, t=(-0.47, 0, 0)))
    with pytest.raises(CalibrationError, match="different intrinsics; not a rectified pair"):
        raw_stereo_calib(path)


def test_raw_stereo_calib_bad_last_row(tmp_path):
    P = _P()
    P[2, 0] = 0.5
    with pytest.raises(CalibrationError, match="last row of K"):
        stereo_calib_from_projections(P, P, (375, 1242))


@pytest.mark.parametrize("cams", [(2, 2), (2, 4), ("a", 1), (1,)])
def test_raw_stereo_calib_bad_cams(tmp_path, cams):
    with pytest.raises(ConfigError, match="cams must be two different camera numbers"):
        raw_stereo_calib(_cam_to_cam(tmp_path / "c.txt"), cams=cams)


def test_stereo_calib_from_projections_rejects(tmp_path):
    with pytest.raises(CalibrationError, match="must be 3x4"):
        stereo_calib_from_projections(np.eye(3), np.eye(3), (1, 1))
    with pytest.raises(CalibrationError, match="NaN or infinite"):
        stereo_calib_from_projections(np.full((3, 4), np.nan), _P(), (1, 1))
    with pytest.raises(ConfigError, match="image size must be two positive integers"):
        stereo_calib_from_projections(_P(), _P(t=(-0.5, 0, 0)), (0, 10))
    with pytest.raises(ConfigError, match="image size must be two positive integers"):
        stereo_calib_from_projections(_P(), _P(t=(-0.5, 0, 0)), ("tall", 10))


def test_odometry_stereo_calib_real_seq06(shared_data):
    calib = odometry_stereo_calib(shared_data / ODO_CALIB)
    assert calib.fx == pytest.approx(707.0912)
    assert calib.baseline == pytest.approx(0.537151, abs=2e-6)  # issue 2: about 0.5372 m
    assert calib.size == (370, 1226)  # from the header of image_0/000000.png


def test_odometry_stereo_calib_colour_pair_missing_in_shared_file(shared_data):
    with pytest.raises(CalibrationError, match=r"calib.txt has no P2 line .*re-extract data_odometry_calib.zip"):
        odometry_stereo_calib(shared_data / ODO_CALIB, cams=(2, 3), size=(370, 1226))


def test_odometry_stereo_calib_size_given(tmp_path):
    write_calib_file(tmp_path / "calib.txt", {"P2": _P(t=(0.06, 0, 0)), "P3": _P(t=(-0.47, 0, 0))})
    calib = odometry_stereo_calib(tmp_path / "calib.txt", cams=(2, 3), size=(10, 20))
    assert calib.size == (10, 20) and calib.baseline == pytest.approx(0.53)


def test_odometry_stereo_calib_size_from_image(tmp_path):
    write_calib_file(tmp_path / "calib.txt", {"P2": _P(), "P3": _P(t=(-0.5, 0, 0))})
    write_png(tmp_path / "image_2" / "000000.png", np.zeros((6, 9, 3), np.uint8))
    assert odometry_stereo_calib(tmp_path / "calib.txt", cams=(2, 3)).size == (6, 9)


def test_odometry_stereo_calib_no_image_for_size(tmp_path):
    write_calib_file(tmp_path / "calib.txt", {"P0": _P(), "P1": _P(t=(-0.5, 0, 0))})
    with pytest.raises(DataLayoutError, match=r"cannot take the image size .* no PNG there; pass size"):
        odometry_stereo_calib(tmp_path / "calib.txt")


def test_odometry_stereo_calib_bad_size(tmp_path):
    write_calib_file(tmp_path / "calib.txt", {"P0": _P(), "P1": _P(t=(-0.5, 0, 0))})
    with pytest.raises(ConfigError, match="image size must be two positive integers"):
        odometry_stereo_calib(tmp_path / "calib.txt", size=(3.5, 4))


_odometry_text = st.lists(
    st.tuples(
        st.sampled_from(["P0", "P1", "P2", "Tr", ""]),
        st.sampled_from([":", " ", ": "]),
        st.lists(st.one_of(st.floats(), st.integers(-5, 800), st.text(max_size=3)), max_size=13),
    ),
    max_size=4,
).map(lambda rows: "\n".join(k + sep + " ".join(map(str, vals)) for k, sep, vals in rows))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=_odometry_text)
def test_odometry_stereo_calib_random_text_gives_calib_or_kitti_error(tmp_path, text):
    (tmp_path / "calib.txt").write_text(text, encoding="utf-8")
    try:
        calib = odometry_stereo_calib(tmp_path / "calib.txt", size=(10, 20))
    except KittiPrepError:
        return
    assert calib.fx > 0 and calib.baseline > 0 and np.isfinite(calib.K).all()


def test_calib_garbled_numbers_are_named_as_text_not_missing(tmp_path):
    from kitti_prep.errors import CalibrationError
    from kitti_prep.io.calib import raw_stereo_calib

    path = tmp_path / "calib_cam_to_cam.txt"
    path.write_text("P_rect_02: nan1.5e+02 0 0 0 0 1 0 0 0 0 1 0\nS_rect_02: 1242 375\n"
                    "P_rect_03: 721 0 609 -387 0 721 172 0 0 0 1 0\n")
    with pytest.raises(CalibrationError, match="P_rect_02 holds text that is not numbers"):
        raw_stereo_calib(path)
