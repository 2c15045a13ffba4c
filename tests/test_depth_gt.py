"""Stage depth_gt: the projected velodyne (or annotated) depth of frame t in gt/depth_gt, its
density in inspect, verify over it, and the monodepth2 adapter's depth_gt from it as
monodepth2's KITTIRAWDataset.get_depth makes it."""

from pathlib import Path

import h5py
import numpy as np
import pytest

from kitti_prep.build.builder import build
from kitti_prep.cli import main
from kitti_prep.stages.pipeline_config import load_pipeline, parse_pipeline
from kitti_prep.errors import ConfigError
from kitti_prep.io.gt import encode_x256
from kitti_prep.io.images import read_png_unchanged
from kitti_prep.io.velodyne import raw_scan_path, velodyne_depth_map
from kitti_prep.synth import generate

REPO = Path(__file__).resolve().parents[1]
DRIVE = "2011_09_26_drive_0001_sync"
SIZE = (94, 310)


def with_depth_gt(**params):
    config = load_pipeline(REPO / "pipelines" / "raw.toml").to_dict()
    stages = config["stages"]
    at = [s["name"] for s in stages].index("triplets") + 1
    config["stages"] = stages[:at] + [{"name": "depth_gt", **params}] + stages[at:]
    config["stages"][-1] = {"name": "resize", "size": list(SIZE)}
    return parse_pipeline(config, "test")


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    root = tmp_path_factory.mktemp("dgt") / "raw"
    generate("raw", root, seed=7, sequences=1, frames=5, size=SIZE, annotated_depth=True)
    return root


def _stored(out):
    with h5py.File(out / "shard-00000.h5", "r") as f:
        keys = list(f["triplets/key"].asstr()[:])
        return keys, f["gt/depth_gt"][:], f["gt/size"][:]


def test_velodyne_depth_is_the_eigen_map(tree, tmp_path, capsys):
    out = tmp_path / "shards"
    build(with_depth_gt(), tree, out)
    keys, stored, sizes = _stored(out)
    date = tree / "2011_09_26"
    for key, row, size in zip(keys, stored, sizes):
        frame = int(key.split("/")[1])
        depth = velodyne_depth_map(date, raw_scan_path(date / DRIVE, frame))
        assert tuple(size) == SIZE and row.dtype == np.uint16
        assert np.array_equal(row, encode_x256(depth, depth > 0, "x", "depth"))
    assert main(["inspect", str(out)]) == 0
    text = capsys.readouterr().out
    density = np.mean([(r > 0).mean() for r in stored])
    assert f"depth_gt              3 of 3 samples with a map; density {100 * density:.2f} %" in text
    assert main(["verify", str(out)]) == 0
    with h5py.File(out / "shard-00000.h5", "r+") as f:
        f["gt/depth_gt"][1, 40, 100] += 7
    assert main(["verify", str(out)]) != 0
    assert "gt/depth_gt" in capsys.readouterr().out


def test_annotated_depth_is_copied_as_stored(tree, tmp_path):
    out = tmp_path / "shards"
    build(with_depth_gt(source="annotated", annotated_root=str(tree / "data_depth_annotated")),
          tree, out)
    keys, stored, _ = _stored(out)
    for key, row in zip(keys, stored):
        png = (tree / "data_depth_annotated" / "train" / DRIVE / "proj_depth" / "groundtruth"
               / "image_02" / f"{key.split('/')[1]}.png")
        assert np.array_equal(row, read_png_unchanged(png))


def test_missing_scan_leaves_that_triplet_without_depth(tree, tmp_path):
    scan = raw_scan_path(tree / "2011_09_26" / DRIVE, 2)
    keep = scan.read_bytes()
    scan.unlink()
    try:
        warnings = []
        build(with_depth_gt(), tree, tmp_path / "shards", warn=warnings.append)
    finally:
        scan.write_bytes(keep)
    keys, _, sizes = _stored(tmp_path / "shards")
    assert sizes[keys.index(f"{DRIVE}/0000000002")].tolist() == [0, 0]
    assert [w for w in warnings if "depth_gt" in w] == [
        f"no depth_gt for {DRIVE}/0000000002: velodyne scan {scan} does not exist (from the raw "
        f"drive's *_sync.zip, velodyne_points/data/)"]


def test_bad_stage_options_are_one_line(tree, tmp_path):
    with pytest.raises(ConfigError, match="source = 'lidar' is not allowed; source must be one "
                                          "of velodyne, annotated"):
        build(with_depth_gt(source="lidar"), tree, tmp_path / "a")
    with pytest.raises(ConfigError, match="annotated_root goes with source"):
        build(with_depth_gt(source="annotated"), tree, tmp_path / "b")


@pytest.mark.train
def test_monodepth2_adapter_depth_gt_is_get_depth(tree, tmp_path):
    import skimage.transform

    from kitti_prep.adapters.monodepth2 import FULL_RES_SHAPE, KittiPrepMonoDataset

    out = tmp_path / "shards"
    build(with_depth_gt(), tree, out)
    ds = KittiPrepMonoDataset(out, [f"{DRIVE} 2 l", f"{DRIVE} 2 r"], SIZE[0], SIZE[1], [0], 1)
    item = ds[0]
    date = tree / "2011_09_26"
    # monodepth2's get_depth: generate_depth_map, then this resize call
    want = skimage.transform.resize(velodyne_depth_map(date, raw_scan_path(date / DRIVE, 2)),
                                    FULL_RES_SHAPE, order=0, preserve_range=True, mode="constant")
    got = item["depth_gt"][0].numpy()
    assert got.shape == FULL_RES_SHAPE and (got > 0).sum() > 1000
    assert np.array_equal(got > 0, want > 0)
    assert np.abs(got - want).max() <= 1 / 256  # stored at 1/256 m steps
    assert float(ds[1]["depth_gt"].max()) == 0.0  # camera 3: not stored
