import pytest

from ..fake_kitti import make_tracking_tree
from kitti_prep.build.builder import build
from kitti_prep.stages.pipeline_config import load_pipeline
from kitti_prep.errors import ConfigError, DataLayoutError
from kitti_prep.io import tracking_split
from kitti_prep.shards import ShardDataset


@pytest.fixture
def tree(tmp_path, shared_data):
    calib = shared_data / "kitti_tracking" / "training" / "calib" / "0001.txt"
    return make_tracking_tree(tmp_path / "trk", calib, hw=(60, 200))


def test_tracking_sequences_real_calibration(tree):
    (spec,) = tracking_split.sequences(tree)
    assert spec.sequence == "0001" and len(spec.frames) == 5
    assert spec.calib.fx == pytest.approx(721.5377) and spec.calib.size == (60, 200)
    assert spec.calib.baseline == pytest.approx(0.5327, abs=5e-4)
    assert spec.frames[2].rel_path == "training/image_02/0001/000002.png"


def test_tracking_build_keys_are_tracking_frame_numbers(tree, tmp_path):
    cfg = load_pipeline("tracking").with_stage_params("egomotion", source="none")
    build(cfg, tree, tmp_path / "out")
    with ShardDataset(tmp_path / "out") as ds:
        assert sorted(ds.keys()) == [f"0001/{i:010d}" for i in (1, 2, 3)]


def test_tracking_preflight_names_missing_partner_and_calib(tree):
    (tree / "training" / "image_03" / "0001" / "000003.png").unlink()
    (tree / "training" / "calib" / "0001.txt").unlink()
    with pytest.raises(DataLayoutError) as err:
        tracking_split.preflight(tree)
    assert "image_03/0001/000003.png" in str(err.value) and "calib/0001.txt" in str(err.value)


def test_tracking_unknown_sequence_and_subset(tree):
    with pytest.raises(DataLayoutError, match="no sequence 0007"):
        tracking_split.sequences(tree, sequences=["7"])
    with pytest.raises(ConfigError, match="subset must be one of training, testing"):
        tracking_split.sequences(tree, subset="val")


def test_tracking_calibration_without_p3(tree):
    calib = tree / "training" / "calib" / "0001.txt"
    calib.write_text("".join(l for l in calib.read_text().splitlines(True) if not l.startswith("P3")))
    with pytest.raises(Exception, match="no P3 line"):
        tracking_split.sequences(tree)
