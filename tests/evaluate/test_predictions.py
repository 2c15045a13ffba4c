"""preds.h5 and KITTI result folders: native crop, low-resolution input, every error branch."""

import h5py
import numpy as np
import pytest

from .evalfakes import BASELINE, FX, write_preds
from kitti_prep.errors import CorruptFileError, DataLayoutError, ShapeError
from kitti_prep.evaluate.predictions import (
    PredictionFile,
    estimate_from_prediction,
    read_submission,
    submission_scenes,
)
from kitti_prep.io.gt import write_disparity
from kitti_prep.io.images import write_png


def test_prediction_file_crops_padding_to_native_size(tmp_path):
    a = np.full((10, 12), 5.0, np.float32)
    b = np.full((8, 14), 7.0, np.float32)
    write_preds(tmp_path / "p.h5", [{"key": "000001/0000000010", "disp": a},
                                    {"key": "000002/0000000010", "disp": b}])
    with PredictionFile(tmp_path / "p.h5") as f:
        assert len(f) == 2 and f.keys == ["000001/0000000010", "000002/0000000010"]
        p = f[1]
        assert p.size == (8, 14) and p.disp.shape == (8, 14) and (p.disp == 7).all()
        assert p.depth.shape == (8, 14) and p.depth[0, 0] == pytest.approx(FX * BASELINE / 7)
        assert p.K.shape == (3, 3) and p.baseline == pytest.approx(BASELINE)


def test_prediction_file_scales_low_resolution_disparity_with_width(tmp_path):
    small = np.full((6, 8), 4.0, np.float32)  # disparity of a 6x8 image of a 12x24 native frame
    write_preds(tmp_path / "p.h5", [{"key": "000001/0000000010", "disp": small, "size": (12, 24),
                                     "depth": np.full((6, 8), 3.0, np.float32)}])
    with PredictionFile(tmp_path / "p.h5") as f:
        p = f[0]
    assert p.disp.shape == (12, 24)
    np.testing.assert_allclose(p.disp, 4.0 * 24 / 8)  # d_native = d_small * W_native / W_small
    np.testing.assert_allclose(p.depth, 3.0)  # metres do not scale
    assert p.instances.shape == (12, 24)


def test_prediction_file_errors(tmp_path):
    with pytest.raises(DataLayoutError, match="none.h5 not found"):
        PredictionFile(tmp_path / "none.h5")
    (tmp_path / "text.h5").write_text("not hdf5")
    with pytest.raises(CorruptFileError, match="not a readable HDF5 file"):
        PredictionFile(tmp_path / "text.h5")
    with h5py.File(tmp_path / "partial.h5", "w") as f:
        f["key"] = np.array(["a/0000000010"], dtype=h5py.string_dtype())
    with pytest.raises(CorruptFileError, match="lacks the dataset.*size, disp"):
        PredictionFile(tmp_path / "partial.h5")
    with h5py.File(tmp_path / "rows.h5", "w") as f:
        f["key"] = np.array(["a/0000000010"], dtype=h5py.string_dtype())
        f["size"] = np.zeros((2, 2), np.int32)
        f["disp"] = np.zeros((1, 3, 3), np.float32)
    with pytest.raises(CorruptFileError, match="size has 2 rows but key has 1"):
        PredictionFile(tmp_path / "rows.h5")


def test_estimate_from_prediction_needs_motion_fields(tmp_path):
    with h5py.File(tmp_path / "d.h5", "w") as f:
        f["key"] = np.array(["000001/0000000010"], dtype=h5py.string_dtype())
        f["size"] = np.array([[4, 5]], np.int32)
        f["disp"] = np.ones((1, 4, 5), np.float32)
    with PredictionFile(tmp_path / "d.h5") as f:
        pred = f[0]
        with pytest.raises(CorruptFileError, match="lacks T_src_tgt, instances"):
            f.require(("T_src_tgt", "instances"), "the flow")
    est = estimate_from_prediction(pred, ("disp_0",))
    assert est["disp_0_valid"].all()
    with pytest.raises(CorruptFileError, match="synthesise its flow"):
        estimate_from_prediction(pred, ("flow",))
    with pytest.raises(CorruptFileError, match="neither depth nor K"):
        estimate_from_prediction(pred, ("depth",))


def test_read_submission_errors(tmp_path):
    disp = np.full((4, 5), 3.0)
    write_disparity(tmp_path / "disp_0" / "000007_10.png", disp)
    assert submission_scenes(tmp_path, "disp_0") == ["000007"]
    out = read_submission(tmp_path, "000007", ("disp_0",), (4, 5))
    np.testing.assert_allclose(out["disp_0"], 3.0)
    with pytest.raises(ShapeError, match="000007_10.png is 5 x 4 px but the ground truth is 6 x 4"):
        read_submission(tmp_path, "000007", ("disp_0",), (4, 6))
    with pytest.raises(DataLayoutError, match=r"flow/000007_10.png not found"):
        read_submission(tmp_path, "000007", ("flow",), (4, 5))
    write_png(tmp_path / "disp_1" / "000007_10.png", np.zeros((4, 5), np.uint8))
    with pytest.raises(CorruptFileError, match="not a KITTI disparity PNG"):
        read_submission(tmp_path, "000007", ("disp_1",), (4, 5))
    with pytest.raises(DataLayoutError, match="empty"):
        submission_scenes(tmp_path, "nothing")


def test_unused_instance_slots_move_with_the_camera(tmp_path):
    inst = np.zeros((6, 8), np.uint8)
    inst[2:4, 2:4] = 1
    T = np.eye(4, dtype=np.float32)
    T[0, 3] = 1.0
    pred = {"key": "000001/0000000010", "disp": np.full((6, 8), 35.0, np.float32),
            "instances": inst, "pseudo_motion": np.stack([[np.eye(4), T]]),
            "instance_class": np.array([0])}  # slot 1 unused: its motion must be ignored
    write_preds(tmp_path / "p.h5", [pred])
    with PredictionFile(tmp_path / "p.h5") as f:
        est = estimate_from_prediction(f[0], ("flow",))
    np.testing.assert_allclose(est["flow"], 0, atol=1e-4)
    with h5py.File(tmp_path / "p.h5", "a") as f:
        f["instance_class"][0, 0] = 3
    with PredictionFile(tmp_path / "p.h5") as f:
        est = estimate_from_prediction(f[0], ("flow",))
    np.testing.assert_allclose(est["flow"][2:4, 2:4, 0], FX * 1.0 / 10.0, rtol=1e-5)


def test_size_source_attribute_marks_rows_stored_at_shard_size(tmp_path):
    import json

    from kitti_prep.evaluate.predictions import resize_prediction

    rows = [{"key": f"00000{i}/0000000010", "disp": np.full((6, 8), 2.0, np.float32)}
            for i in range(2)]
    write_preds(tmp_path / "p.h5", rows)
    with h5py.File(tmp_path / "p.h5", "a") as f:
        f.attrs["size_source"] = "mixed"
        f.attrs["shard_size_keys"] = json.dumps(["000001/0000000010"])
    with PredictionFile(tmp_path / "p.h5") as f:
        assert [f[i].native for i in range(2)] == [True, False]
        big = resize_prediction(f[1], (12, 24))
    assert big.size == (12, 24) and big.native
    np.testing.assert_allclose(big.disp, 2.0 * 24 / 8)
    assert big.K[0, 0] == pytest.approx(FX * 3) and big.depth.shape == (12, 24)
