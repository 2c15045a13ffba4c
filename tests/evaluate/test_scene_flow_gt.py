"""Locating scene flow 2015 ground truth for evaluation: keys, preflight, calibration."""

import numpy as np
import pytest

from .evalfakes import BASELINE, FX, write_scene
from kitti_prep.errors import ConfigError, DataLayoutError
from kitti_prep.evaluate import scene_flow_gt as sfgt


@pytest.mark.parametrize("key, scene", [("000046/0000000010", "000046"), ("000046", "000046"),
                                        ("000046_10", "000046"),
                                        ("training_000012/0000000010", "000012")])
def test_scene_of_key(key, scene):
    assert sfgt.scene_of_key(key) == scene


def test_scene_of_key_errors():
    with pytest.raises(ConfigError, match="frame 9 of its scene"):
        sfgt.scene_of_key("000046/9")
    with pytest.raises(ConfigError, match="names no scene"):
        sfgt.scene_of_key("drive/0000000010")


def test_preflight_names_missing_root_and_files(tmp_path, small_gt):
    with pytest.raises(DataLayoutError, match="data_scene_flow/training not found"):
        sfgt.preflight(tmp_path, ["000000"], ("disp_occ_0",))
    write_scene(tmp_path, "000000", {k: v for k, v in small_gt.items() if "flow" not in k})
    sfgt.preflight(tmp_path, ["000000"], ("disp_occ_0", "obj_map"))
    with pytest.raises(DataLayoutError, match=r"flow_occ/000000_10.png.*flow_occ/000001_10.png"):
        sfgt.preflight(tmp_path, ["000000", "000001"], ("flow_occ",))


def test_load_gt_adds_optional_noc_and_reads_calib(tmp_path, small_gt):
    gt = dict(small_gt, disp_noc_0=small_gt["disp_occ_0"],
              disp_noc_0_valid=small_gt["disp_occ_0_valid"])
    write_scene(tmp_path, "000003", gt)
    out = sfgt.load_gt(tmp_path, "000003", ("disp_occ_0", "obj_map"))
    assert set(out) == {"disp_occ_0", "disp_occ_0_valid", "obj_map", "disp_noc_0",
                        "disp_noc_0_valid"}
    np.testing.assert_array_equal(out["disp_occ_0_valid"], small_gt["disp_occ_0_valid"])
    calib = sfgt.load_calib(tmp_path, "000003")
    assert calib.fx == pytest.approx(FX) and calib.baseline == pytest.approx(BASELINE)
    assert sfgt.load_calib(tmp_path, "000099") is None
    # the calibration archive unpacked inside data_scene_flow/ is found too
    official = sfgt.calib_path(tmp_path, "000003")
    inside = tmp_path / "data_scene_flow" / "training" / "calib_cam_to_cam" / "000003.txt"
    inside.parent.mkdir(parents=True)
    official.rename(inside)
    assert sfgt.calib_path(tmp_path, "000003") == inside
    assert sfgt.load_calib(tmp_path, "000003").fx == pytest.approx(FX)
