"""Scene flow 2015 readers: flow2015 (frames 9, 10, 11 + GT) and flow2015_multiview."""

import pytest

from kitti_prep.errors import CalibrationError, ConfigError, DataLayoutError
from kitti_prep.io import flow2015
from .io_trees import write_cam_to_cam


def test_flow2015_sequences_frames_gt_and_calib(flow_tree):
    root = flow_tree()
    specs = flow2015.sequences(root)
    assert [s.sequence for s in specs] == ["000000", "000046"]
    spec = specs[1]
    assert spec.group == "000046" and spec.triplet_centres == (10,) and not spec.grey
    assert [f.index for f in spec.frames] == [9, 10, 11]
    assert [f.rel_path for f in spec.frames] == [
        "data_scene_flow_multiview/training/image_2/000046_09.png",
        "data_scene_flow/training/image_2/000046_10.png",
        "data_scene_flow/training/image_2/000046_11.png",
    ]
    assert spec.frames[0].right_path == str(root / "data_scene_flow_multiview/training/image_3/000046_09.png")
    assert spec.frames[2].right_path == str(root / "data_scene_flow/training/image_3/000046_11.png")
    gt = spec.frames[1].gt_paths
    assert sorted(gt) == sorted(flow2015.GT_REQUIRED + flow2015.GT_OPTIONAL)
    assert gt["flow_occ"] == str(root / "data_scene_flow/training/flow_occ/000046_10.png")
    assert spec.frames[0].gt_paths == {} and spec.frames[2].gt_paths == {}
    assert all(f.timestamp_ns is None and f.pose is None for f in spec.frames)
    assert spec.calib.fx == pytest.approx(721.5377) and spec.calib.size == (375, 1242)
    assert spec.calib.baseline == pytest.approx(0.53, abs=1e-9)


def test_flow2015_noc_gt_optional(flow_tree):
    spec = flow2015.sequences(flow_tree(noc=False))[0]
    assert sorted(spec.frames[1].gt_paths) == sorted(flow2015.GT_REQUIRED)


def test_flow2015_calib_fallback_inside_data_scene_flow(flow_tree):
    root = flow_tree(calib_in="data_scene_flow")
    assert flow2015.preflight(root) == ["000000", "000046"]
    assert flow2015.sequences(root)[0].calib.size == (375, 1242)


def test_flow2015_filter_and_limits(flow_tree):
    root = flow_tree()
    assert [s.sequence for s in flow2015.sequences(root, sequences=[46])] == ["000046"]
    assert [s.sequence for s in flow2015.sequences(root, sequences="000000")] == ["000000"]
    assert len(flow2015.sequences(root, max_sequences=1)) == 1
    assert [f.index for f in flow2015.sequences(root, max_frames=2)[0].frames] == [9, 10]


def test_flow2015_unknown_scene(flow_tree):
    with pytest.raises(DataLayoutError, match=r"flow2015 tree under .* has no sequence 000007 \(found: 000000, 000046\)"):
        flow2015.sequences(flow_tree(), sequences=["7"])


def test_flow2015_unknown_scene_name(flow_tree):
    with pytest.raises(DataLayoutError, match="has no sequence scene46"):
        flow2015.preflight(flow_tree(), sequences=["scene46"])


def test_flow2015_bad_max_frames(flow_tree):
    with pytest.raises(ConfigError, match="max_frames must be a positive integer"):
        flow2015.sequences(flow_tree(), max_frames=0)


def test_flow2015_preflight_missing_root(tmp_path):
    with pytest.raises(DataLayoutError, match=r"flow2015 root .*nowhere does not exist.*KITTI_ROOT"):
        flow2015.preflight(tmp_path / "nowhere")


def test_flow2015_preflight_empty_root_names_every_folder(tmp_path):
    with pytest.raises(DataLayoutError) as info:
        flow2015.preflight(tmp_path)
    message = str(info.value)
    assert "8 paths are missing" in message
    for folder in ("data_scene_flow/training/image_2/", "data_scene_flow/training/image_3/",
                   "data_scene_flow_multiview/training/image_2/", "data_scene_flow/training/obj_map/"):
        assert folder in message


def test_flow2015_preflight_no_scene(flow_tree):
    root = flow_tree(scenes=())
    (root / "data_scene_flow/training/image_2").mkdir(parents=True)
    with pytest.raises(DataLayoutError, match=r"image_2/NNNNNN_10.png \(no scene found\)"):
        flow2015.preflight(root)


def test_flow2015_preflight_names_each_missing_file(flow_tree):
    root = flow_tree()
    (root / "data_scene_flow/training/image_3/000046_11.png").unlink()
    (root / "data_scene_flow/training/image_2/000000_11.png").unlink()
    (root / "data_scene_flow_multiview/training/image_2/000046_09.png").unlink()
    (root / "data_scene_flow/training/disp_occ_1/000000_10.png").unlink()
    (root / "data_scene_flow_calib/training/calib_cam_to_cam/000046.txt").unlink()
    with pytest.raises(DataLayoutError) as info:
        flow2015.sequences(root)
    message = str(info.value)
    assert "5 paths are missing" in message
    for path in ("data_scene_flow/training/image_3/000046_11.png",
                 "data_scene_flow/training/image_2/000000_11.png",
                 "data_scene_flow_multiview/training/image_2/000046_09.png",
                 "data_scene_flow/training/disp_occ_1/000000_10.png",
                 "data_scene_flow_calib/training/calib_cam_to_cam/000046.txt (data_scene_flow_calib.zip)"):
        assert path in message


def test_flow2015_preflight_missing_multiview_folder_is_listed_once(flow_tree):
    root = flow_tree()
    for p in sorted((root / "data_scene_flow_multiview/training/image_3").iterdir()):
        p.unlink()
    (root / "data_scene_flow_multiview/training/image_3").rmdir()
    with pytest.raises(DataLayoutError, match=r"1 path is missing: data_scene_flow_multiview/training/image_3/ "
                       r"\(data_scene_flow_multiview.zip\)"):
        flow2015.preflight(root)


def test_flow2015_preflight_lists_first_ten_and_count(flow_tree):
    root = flow_tree(scenes=range(12))
    for n in range(12):
        (root / f"data_scene_flow/training/obj_map/{n:06d}_10.png").unlink()
    with pytest.raises(DataLayoutError, match=r"12 paths are missing: .*000009_10.png; \.\.\. and 2 more"):
        flow2015.preflight(root)


def test_flow2015_bad_scene_calibration(flow_tree):
    root = flow_tree()
    write_cam_to_cam(root / "data_scene_flow_calib/training/calib_cam_to_cam/000046.txt", drop=("P_rect_03",))
    with pytest.raises(CalibrationError, match=r"000046.txt has no P_rect_03 line .*data_scene_flow_calib.zip"):
        flow2015.sequences(root)


def test_multiview_sequences_all_frames_with_fallback_for_10_11(flow_tree):
    root = flow_tree()
    specs = flow2015.multiview_sequences(root)
    assert [s.sequence for s in specs] == ["testing_000003", "training_000000", "training_000046"]
    spec = specs[2]
    assert spec.group == "training_000046" and spec.triplet_centres is None
    assert [f.index for f in spec.frames] == list(range(21))
    assert spec.frames[10].rel_path == "data_scene_flow/training/image_2/000046_10.png"  # fallback
    assert spec.frames[11].right_path == str(root / "data_scene_flow/training/image_3/000046_11.png")
    assert spec.frames[12].rel_path == "data_scene_flow_multiview/training/image_2/000046_12.png"
    assert specs[0].frames[10].rel_path == "data_scene_flow_multiview/testing/image_2/000003_10.png"
    assert all(f.gt_paths == {} and f.timestamp_ns is None for f in spec.frames)


def test_multiview_subsets_filter_and_limits(flow_tree):
    root = flow_tree()
    assert [s.sequence for s in flow2015.multiview_sequences(root, subsets=("testing",))] == ["testing_000003"]
    specs = flow2015.multiview_sequences(root, sequences=["training_000046"], max_frames=5)
    assert [f.index for f in specs[0].frames] == [0, 1, 2, 3, 4]
    assert len(flow2015.multiview_sequences(root, max_sequences=2)) == 2


def test_multiview_gaps_are_kept(flow_tree):
    root = flow_tree()
    for cam in ("image_2", "image_3"):
        (root / f"data_scene_flow_multiview/testing/{cam}/000003_05.png").unlink()
    spec = flow2015.multiview_sequences(root, subsets="testing")[0]
    assert [f.index for f in spec.frames] == [i for i in range(21) if i != 5]


def test_multiview_bad_subsets(flow_tree):
    with pytest.raises(ConfigError, match="subsets must be some of"):
        flow2015.multiview_sequences(flow_tree(), subsets=("train",))
    with pytest.raises(ConfigError, match="subsets must be some of"):
        flow2015.multiview_preflight(flow_tree(), subsets=())


def test_multiview_preflight_missing_right_image_and_calib(flow_tree):
    root = flow_tree()
    (root / "data_scene_flow_multiview/testing/image_3/000003_07.png").unlink()
    (root / "data_scene_flow_calib/training/calib_cam_to_cam/000000.txt").unlink()
    with pytest.raises(DataLayoutError) as info:
        flow2015.multiview_preflight(root)
    message = str(info.value)
    assert "flow2015_multiview tree" in message and "2 paths are missing" in message
    assert "data_scene_flow_multiview/testing/image_3/000003_07.png" in message
    assert "data_scene_flow_calib/training/calib_cam_to_cam/000000.txt" in message


def test_multiview_preflight_missing_subset_folders(flow_tree):
    root = flow_tree(testing=())
    with pytest.raises(DataLayoutError, match=r"2 paths are missing: data_scene_flow_multiview/testing/image_2/ .*"
                       r"data_scene_flow_multiview/testing/image_3/"):
        flow2015.multiview_preflight(root)


def test_multiview_preflight_no_scene(tmp_path):
    for cam in ("image_2", "image_3"):
        (tmp_path / "data_scene_flow_multiview/training" / cam).mkdir(parents=True)
    with pytest.raises(DataLayoutError, match=r"NNNNNN_XX.png \(no scene found\)"):
        flow2015.multiview_preflight(tmp_path, subsets=["training"])


def test_multiview_unknown_sequence(flow_tree):
    with pytest.raises(DataLayoutError, match="has no sequence training_000099"):
        flow2015.multiview_sequences(flow_tree(), sequences=["training_000099"])


def test_scene_flow_preflight_dispatch(flow_tree):
    root = flow_tree()
    assert flow2015.scene_flow_preflight(root) == ["000000", "000046"]
    assert flow2015.scene_flow_preflight(root, "flow2015_multiview", subsets=["testing"]) == ["testing_000003"]
    with pytest.raises(ConfigError, match="unknown scene flow split 'raw'"):
        flow2015.scene_flow_preflight(root, "raw")


def test_flow2015_preflight_real_shared_sample_names_missing_parts(shared_data):
    # The shared sample holds training/image_2 ... directly, not under data_scene_flow/.
    with pytest.raises(DataLayoutError, match=r"data_scene_flow/training/image_2/ \(data_scene_flow.zip\)"
                       r".*training/ sits directly under the root: unpack each archive into a folder"):
        flow2015.preflight(shared_data / "kitti_scene_flow_2015")


def test_multiview_preflight_flat_unpack_hint(shared_data):
    with pytest.raises(DataLayoutError, match="training/ sits directly under the root"):
        flow2015.multiview_preflight(shared_data / "kitti_scene_flow_2015")


def test_multiview_preflight_checks_only_selected_sequences(flow_tree):
    root = flow_tree()
    (root / "data_scene_flow_multiview/testing/image_3/000003_07.png").unlink()
    assert flow2015.multiview_preflight(root, sequences=["training_000046"]) == ["training_000046"]
    with pytest.raises(DataLayoutError, match="000003_07.png"):
        flow2015.multiview_preflight(root, sequences=["testing_000003"])
