"""ShardWriter: round trips of every field, frame dedup, atomicity, determinism, errors."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from kitti_prep import SCHEMA_VERSION, __version__
from kitti_prep.errors import ConfigError, ShapeError, ShardError
from kitti_prep.geometry import scale_intrinsics
from kitti_prep.sample import Triplet
from kitti_prep.shards import Manifest, ShardEntry, ShardWriter, read_sample, sha256_file

from .helpers import ATTRS, SIZE, make_frames, make_triplets, write_shard


def _read_all(path):
    with h5py.File(path, "r") as f:
        return [read_sample(f, i) for i in range(f["triplets/key"].shape[0])]


def test_writer_round_trips_every_field(tmp_path):
    frames = make_frames("seq", 6)
    trips = make_triplets(frames)
    write_shard(tmp_path / "s.h5", trips)
    samples = _read_all(tmp_path / "s.h5")
    m = max(len(t.instance_class) for t in trips)
    assert len(samples) == len(trips)
    for s, t in zip(samples, trips):
        assert s["key"] == t.key
        np.testing.assert_array_equal(s["left"], np.stack([f.left for f in t.frames]))
        np.testing.assert_array_equal(s["right"], np.stack([f.right for f in t.frames]))
        np.testing.assert_array_equal(s["K"], t.frames[1].calib.K.astype(np.float32))
        assert s["K"].dtype == np.float32
        assert s["baseline"] == np.float32(t.frames[1].calib.baseline)
        np.testing.assert_array_equal(s["timestamp_ns"], [f.timestamp_ns for f in t.frames])
        assert s["timestamp_ns"].dtype == np.int64
        np.testing.assert_array_equal(s["T_src_tgt"], t.T_src_tgt.astype(np.float32))
        np.testing.assert_array_equal(s["vo_inliers"], t.vo_inliers)
        np.testing.assert_array_equal(s["vo_rmse"], t.vo_rmse)
        np.testing.assert_array_equal(s["vo_ok"], t.vo_ok)
        assert s["vo_ok"].dtype == bool
        np.testing.assert_array_equal(s["instances"], t.instances)
        k = len(t.instance_class)
        assert s["instance_class"].shape == (m,) and s["instance_class"].dtype == np.int16
        np.testing.assert_array_equal(s["instance_class"][:k], t.instance_class)
        assert (s["instance_class"][k:] == 0).all()
        np.testing.assert_array_equal(s["instance_score"][:k], t.instance_score)
        assert np.isnan(s["instance_score"][k:]).all()
        assert "gt" not in s


def test_writer_stores_each_shared_frame_once(tmp_path):
    frames = make_frames("seq", 5)
    info = write_shard(tmp_path / "s.h5", make_triplets(frames))
    assert (info.n_frames, info.n_triplets) == (5, 3)
    with h5py.File(tmp_path / "s.h5", "r") as f:
        assert f["frames/left"].shape == (5, *SIZE, 3)
        assert list(f["frames/key"].asstr()[:]) == [fr.key for fr in frames]
        np.testing.assert_array_equal(f["triplets/frames"][:], [[0, 1, 2], [1, 2, 3], [2, 3, 4]])


def test_writer_info_matches_file(tmp_path):
    frames = make_frames("b", 4) + make_frames("a", 3, seed=3)
    trips = make_triplets(frames[:4]) + make_triplets(frames[4:])
    info = write_shard(tmp_path / "s.h5", trips)
    assert info.file == "s.h5"
    assert info.sequences == ("a", "b")
    assert info.sha256 == sha256_file(tmp_path / "s.h5")
    assert info.size_bytes == (tmp_path / "s.h5").stat().st_size
    assert info.instance_drops == {"small": 1 + 2 + 1, "unmatched": 3}
    entry = ShardEntry.from_info(info)
    assert (entry.frames, entry.triplets, entry.sequences) == (7, 3, ("a", "b"))


def test_writer_records_file_attrs(tmp_path):
    write_shard(tmp_path / "s.h5", make_triplets(make_frames("seq", 3)), compression="gzip",
                compression_opts=4, attrs={**ATTRS, "split": "raw"})
    with h5py.File(tmp_path / "s.h5", "r") as f:
        a = f.attrs
        assert a["schema_version"] == SCHEMA_VERSION
        assert a["package_version"] == __version__
        assert a["config"] == '{"resize":[24,40],"split":"test"}'
        assert a["egomotion_source"] == "gt"
        assert a["created"] == "2026-01-01T00:00:00Z"
        assert a["split"] == "raw"
        assert (a["compression"], a["compression_opts"]) == ("gzip", 4)
        assert f["frames/left"].compression == "gzip"
        assert f["frames/left"].chunks == (1, *SIZE, 3)
        assert f["triplets/instances"].chunks == (1, 3, *SIZE)


def test_writer_compresses_instances_when_images_are_raw(tmp_path):
    write_shard(tmp_path / "s.h5", make_triplets(make_frames("seq", 3)), compression="none")
    with h5py.File(tmp_path / "s.h5", "r") as f:
        assert f["frames/left"].compression is None
        assert f["triplets/instances"].compression == "gzip"
        assert f.attrs["compression"] == "none"


@pytest.mark.parametrize("codec", ["lzf", pytest.param("blosc-lz4", marks=pytest.mark.blosc),
                                   pytest.param("blosc-zstd", marks=pytest.mark.blosc)])
def test_writer_optional_codecs_round_trip(tmp_path, codec):
    trips = make_triplets(make_frames("seq", 4))
    write_shard(tmp_path / "s.h5", trips, compression=codec)
    samples = _read_all(tmp_path / "s.h5")
    np.testing.assert_array_equal(samples[1]["left"], np.stack([f.left for f in trips[1].frames]))
    with h5py.File(tmp_path / "s.h5", "r") as f:
        assert f.attrs["compression"] == codec


def test_writer_defaults_for_missing_motion_and_instances(tmp_path):
    frames = make_frames("seq", 3)
    write_shard(tmp_path / "s.h5", [Triplet(frames=tuple(frames))])
    (s,) = _read_all(tmp_path / "s.h5")
    np.testing.assert_array_equal(s["T_src_tgt"], np.tile(np.eye(4, dtype=np.float32), (2, 1, 1)))
    np.testing.assert_array_equal(s["instances"], np.zeros((3, *SIZE), np.uint8))
    assert s["instance_class"].shape == (0,)
    np.testing.assert_array_equal(s["vo_inliers"], [-1, -1])
    assert not s["vo_ok"].any()


def test_writer_fixed_max_instances_pads(tmp_path):
    trips = make_triplets(make_frames("seq", 4), m=2)
    write_shard(tmp_path / "s.h5", trips, max_instances=5)
    s = _read_all(tmp_path / "s.h5")[0]
    assert s["instance_class"].shape == (5,)
    np.testing.assert_array_equal(s["instance_class"][2:], 0)


def test_writer_gt_padded_to_largest_and_cropped_back(tmp_path):
    frames = make_frames("seq", 6)
    trips = make_triplets(frames, gt=True)
    trips[1].gt["K_native"] = np.diag([700.0, 701.0, 1.0])
    write_shard(tmp_path / "s.h5", trips)
    with h5py.File(tmp_path / "s.h5", "r") as f:
        sizes = [t.gt["disp_occ_0"].shape for t in trips]
        assert f["gt/disp_occ_0"].shape[1:] == (max(h for h, _ in sizes), max(w for _, w in sizes))
        assert f["gt/flow_occ"].shape[3:] == (2,)
        samples = [read_sample(f, i) for i in range(len(trips))]
    for s, t in zip(samples, trips):
        np.testing.assert_array_equal(s["size_native"], t.gt["disp_occ_0"].shape)
        for name in ("disp_occ_0", "disp_occ_0_valid", "flow_occ", "obj_map"):
            np.testing.assert_array_equal(s["gt"][name], t.gt[name])
            assert s["gt"][name].dtype == t.gt[name].dtype
    np.testing.assert_array_equal(samples[1]["K_native"], np.diag([700.0, 701.0, 1.0]).astype(np.float32))
    K0 = scale_intrinsics(trips[0].frames[1].calib.K, SIZE, trips[0].gt["disp_occ_0"].shape)
    np.testing.assert_allclose(samples[0]["K_native"], K0, rtol=1e-6)


def test_writer_gt_mixed_rows_without_gt(tmp_path):
    trips = make_triplets(make_frames("seq", 5), gt=True)
    trips[0].gt = None
    write_shard(tmp_path / "s.h5", trips)
    samples = _read_all(tmp_path / "s.h5")
    assert "gt" not in samples[0] and "K_native" not in samples[0]
    np.testing.assert_array_equal(samples[2]["gt"]["obj_map"], trips[2].gt["obj_map"])


def test_writer_exception_leaves_no_file(tmp_path):
    trips = make_triplets(make_frames("seq", 4))
    with pytest.raises(RuntimeError, match="boom"):
        with ShardWriter(tmp_path / "s.h5", attrs=ATTRS, image_size=SIZE) as w:
            w.add(trips[0])
            assert list(tmp_path.glob("s.h5.*.tmp")) and not (tmp_path / "s.h5").exists()
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_writer_bad_record_leaves_previous_shard_untouched(tmp_path):
    trips = make_triplets(make_frames("seq", 4))
    info = write_shard(tmp_path / "s.h5", trips)
    bad = make_triplets(make_frames("seq", 3, size=(10, 10)), size=(10, 10))
    with pytest.raises(ShapeError, match=r"seq/0000000000 left image is \(10, 10, 3\)"):
        write_shard(tmp_path / "s.h5", bad)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.h5"]
    assert sha256_file(tmp_path / "s.h5") == info.sha256


@pytest.mark.parametrize("codec", ["none", "gzip"])
def test_writer_rewrite_is_byte_identical(tmp_path, codec):
    trips = make_triplets(make_frames("seq", 6), gt=True)
    a = write_shard(tmp_path / "a.h5", trips, compression=codec)
    b = write_shard(tmp_path / "b.h5", trips, compression=codec)
    assert a.sha256 == b.sha256
    assert (tmp_path / "a.h5").read_bytes() == (tmp_path / "b.h5").read_bytes()


def test_writer_empty_shard_is_valid(tmp_path):
    info = write_shard(tmp_path / "s.h5", [])
    assert (info.n_frames, info.n_triplets) == (0, 0)
    with h5py.File(tmp_path / "s.h5", "r") as f:
        assert f["frames/left"].shape == (0, *SIZE, 3)


def test_writer_error_missing_attrs(tmp_path):
    with pytest.raises(ConfigError, match="lack egomotion_source, created"):
        ShardWriter(tmp_path / "s.h5", attrs={"config": {}})


def test_writer_error_unknown_codec(tmp_path):
    with pytest.raises(ConfigError, match="unknown shard compression 'zip'; valid: none, gzip"):
        ShardWriter(tmp_path / "s.h5", attrs=ATTRS, compression="zip")


def test_writer_error_bad_level(tmp_path):
    with pytest.raises(ConfigError, match="integer level 0-9, got 12"):
        ShardWriter(tmp_path / "s.h5", attrs=ATTRS, compression="gzip", compression_opts=12)
    with pytest.raises(ConfigError, match="'lzf' takes no compression_opts"):
        ShardWriter(tmp_path / "s.h5", attrs=ATTRS, compression="lzf", compression_opts=1)


def test_writer_error_missing_folder(tmp_path):
    with pytest.raises(ShardError, match="does not exist; create it first"):
        ShardWriter(tmp_path / "nope" / "s.h5", attrs=ATTRS)


def test_writer_error_bad_sizes_and_limits(tmp_path):
    with pytest.raises(ConfigError, match="image_size must be"):
        ShardWriter(tmp_path / "s.h5", attrs=ATTRS, image_size=(0, 4))
    with pytest.raises(ConfigError, match="max_instances must be None or an int in 0..255"):
        ShardWriter(tmp_path / "s.h5", attrs=ATTRS, max_instances=300)
    with pytest.raises(ConfigError, match="not storable"):
        ShardWriter(tmp_path / "s.h5", attrs={**ATTRS, "x": object()})


def test_writer_error_too_many_instances(tmp_path):
    trips = make_triplets(make_frames("seq", 3), m=3)
    with pytest.raises(ShapeError, match="has 3 instances, more than this shard's max_instances 2"):
        write_shard(tmp_path / "s.h5", trips, max_instances=2)
    assert list(tmp_path.iterdir()) == []


def test_writer_error_label_id_without_class(tmp_path):
    (t,) = make_triplets(make_frames("seq", 3), m=2)
    t.instance_class, t.instance_score = t.instance_class[:1], t.instance_score[:1]
    with pytest.raises(ShapeError, match="label id 2 but instance_class has 1 entries"):
        write_shard(tmp_path / "s.h5", [t])


def test_writer_error_wrong_shapes(tmp_path):
    (t,) = make_triplets(make_frames("seq", 3))
    t.T_src_tgt = np.eye(4)
    with pytest.raises(ShapeError, match=r"T_src_tgt must have shape \(2, 4, 4\), got \(4, 4\)"):
        write_shard(tmp_path / "s.h5", [t])
    (t,) = make_triplets(make_frames("seq", 3))
    t.instances = np.zeros((3, 5, 5), np.uint8)
    with pytest.raises(ShapeError, match=r"instances must be \(3, 24, 40\)"):
        write_shard(tmp_path / "s.h5", [t])
    (t,) = make_triplets(make_frames("seq", 3))
    t.instance_score = np.zeros(7, np.float32)
    with pytest.raises(ShapeError, match="must both have shape"):
        write_shard(tmp_path / "s.h5", [t])
    (t,) = make_triplets(make_frames("seq", 3))
    t.frames[0].right = None
    with pytest.raises(ShapeError, match="has no right image"):
        write_shard(tmp_path / "s.h5", [t])


def test_writer_error_gt_inconsistent(tmp_path):
    trips = make_triplets(make_frames("seq", 4), gt=True)
    del trips[1].gt["obj_map"]
    with pytest.raises(ShapeError, match="but this shard's gt holds"):
        write_shard(tmp_path / "s.h5", trips)
    (t,) = make_triplets(make_frames("seq", 3), gt=True)
    t.gt["obj_map"] = np.zeros((3, 3), np.uint8)
    with pytest.raises(ShapeError, match="share one native"):
        write_shard(tmp_path / "s.h5", [t])


def test_writer_closed_writer_refuses_add(tmp_path):
    trips = make_triplets(make_frames("seq", 4))
    w = ShardWriter(tmp_path / "s.h5", attrs=ATTRS, image_size=SIZE)
    w.add(trips[0])
    info = w.close()
    assert w.close() is info
    with pytest.raises(ShardError, match="already closed"):
        w.add(trips[1])


def test_manifest_entry_from_writer_round_trips(tmp_path):
    info = write_shard(tmp_path / "s.h5", make_triplets(make_frames("seq", 4)))
    m = Manifest(split="x", shards=[ShardEntry.from_info(info)])
    m.write(tmp_path / "manifest.json")
    assert Manifest.read(tmp_path).shards[0] == ShardEntry.from_info(info)


def test_writer_small_fields_flush_across_chunks(tmp_path, monkeypatch):
    import kitti_prep.shards.writer as writer

    monkeypatch.setattr(writer, "SMALL_CHUNK", 2)
    frames = make_frames("seq", 8)
    trips = make_triplets(frames, m=1)
    trips[4] = make_triplets(frames[3:6], m=3, seed=9)[0]  # M grows after two flushes
    write_shard(tmp_path / "s.h5", trips)
    with h5py.File(tmp_path / "s.h5", "r") as f:
        assert f["frames/K"].chunks == (2, 3, 3)
        samples = [read_sample(f, i) for i in range(len(trips))]
    assert [s["key"] for s in samples] == [t.key for t in trips]
    for s, t in zip(samples, trips):
        k = len(t.instance_class)
        assert s["instance_class"].shape == (3,)
        np.testing.assert_array_equal(s["instance_class"][:k], t.instance_class)
        assert (s["instance_class"][k:] == 0).all() and np.isnan(s["instance_score"][k:]).all()
        np.testing.assert_array_equal(s["K"], t.frames[1].calib.K.astype(np.float32))
        np.testing.assert_array_equal(s["vo_rmse"], t.vo_rmse)


def test_writer_rejected_triplet_leaves_shard_consistent(tmp_path):
    trips = make_triplets(make_frames("seq", 6), gt=True)
    bad = make_triplets(make_frames("bad", 3, seed=5), gt=True)[0]
    bad.gt["obj_map"] = bad.gt["obj_map"].astype(np.int32)
    with ShardWriter(tmp_path / "s.h5", attrs=ATTRS, image_size=SIZE) as w:
        w.add(trips[0])
        with pytest.raises(ShapeError, match=r"gt\['obj_map'\] is .* int32, the shard stores"):
            w.add(bad)
        for t in trips[1:]:
            w.add(t)
    assert (w.info.n_frames, w.info.n_triplets, w.info.sequences) == (6, 4, ("seq",))
    samples = _read_all(tmp_path / "s.h5")
    assert [s["key"] for s in samples] == [t.key for t in trips]
    np.testing.assert_array_equal(samples[3]["gt"]["obj_map"], trips[3].gt["obj_map"])


def test_blosc_without_hdf5plugin_is_a_clear_error(tmp_path, monkeypatch):
    import sys

    from kitti_prep.shards import open_shard

    write_shard(tmp_path / "s.h5", make_triplets(make_frames("seq", 3)))
    with h5py.File(tmp_path / "s.h5", "r+") as f:  # as a Blosc shard records its codec
        f.attrs["compression"] = "blosc-lz4"
    monkeypatch.setitem(sys.modules, "hdf5plugin", None)  # import hdf5plugin now fails
    with pytest.raises(ConfigError, match="'blosc-zstd' needs hdf5plugin"):
        ShardWriter(tmp_path / "t.h5", attrs=ATTRS, compression="blosc-zstd")
    with pytest.raises(ShardError, match="compressed with blosc-lz4, which needs hdf5plugin"):
        open_shard(tmp_path / "s.h5")


def test_writer_real_kitti_frames_round_trip_losslessly(tmp_path, shared_data):
    from kitti_prep.geometry import resize_image
    from kitti_prep.io.images import read_rgb

    base = shared_data / "kitti_scene_flow_2015/training"
    left = resize_image(read_rgb(base / "image_2/000046_10.png"), (192, 640))
    right = resize_image(read_rgb(base / "image_3/000046_10.png"), (192, 640))
    frames = make_frames("000046", 3, size=(192, 640))
    for fr in frames:
        fr.left, fr.right = left, right
    write_shard(tmp_path / "s.h5", make_triplets(frames, size=(192, 640)), image_size=(192, 640),
                compression="gzip")
    (s,) = _read_all(tmp_path / "s.h5")
    np.testing.assert_array_equal(s["left"][1], left)
    np.testing.assert_array_equal(s["right"][2], right)
    with h5py.File(tmp_path / "s.h5", "r") as f:
        ds = f["frames/left"]
        assert ds.id.get_storage_size() < ds.size  # gzip shrinks real images (by about 1.3x)
