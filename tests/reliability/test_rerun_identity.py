"""A rerun into a finished folder after a change of root, input files, masks or options is either
byte-identical to a fresh build of the new inputs, or refused with one line naming the change."""

from __future__ import annotations

import json
import os
import shutil

import numpy as np
import pytest

from .reliability_helpers import make_raw_tree, output_files, pipeline_toml, write_masks
from kitti_prep.cli import main
from kitti_prep.io.images import read_rgb, write_png
from kitti_prep.shards import Manifest, ShardDataset, verify


def _drive(n: int) -> str:
    return f"2011_09_26_drive_{n:04d}_sync"


@pytest.fixture
def pipeline(tmp_path):
    """The raw pipeline with one 6-frame drive per task."""
    from kitti_prep.stages.pipeline_config import load_pipeline

    path = tmp_path / "raw_small.toml"
    path.write_text(pipeline_toml(load_pipeline("raw").to_dict(), frames_per_shard=6))
    return path


def _build(capsys, pipeline, root, out, *extra):
    code = main(["build", "--split", str(pipeline), "--root", str(root), "--out", str(out),
                 "--egomotion", "none", "-q", "--json", *extra])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    return json.loads(captured.out), captured.err


def _same_as_fresh(capsys, pipeline, root, out, fresh, *extra):
    """Rerun into ``out``, build ``fresh`` from scratch; both folders must hold the same bytes."""
    report, err = _build(capsys, pipeline, root, out, *extra)
    _build(capsys, pipeline, root, fresh, *extra)
    assert output_files(out) == output_files(fresh)
    assert verify(out).ok
    return report, err


def test_rerun_after_each_change_equals_a_fresh_build(tmp_path, capsys, pipeline, monkeypatch):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    root = make_raw_tree(tmp_path / "raw", frames=6, drive_number=2)
    out = tmp_path / "out"
    fresh = iter(tmp_path / f"fresh{i}" for i in range(20))

    # 1. --max-sequences 1 on a tree of drive 0002 alone, then drive 0001 appears (sorted first)
    _build(capsys, pipeline, root, out, "--max-sequences", "1")
    make_raw_tree(root, frames=6, seed=1, drive_number=1)
    report, _ = _same_as_fresh(capsys, pipeline, root, out, next(fresh), "--max-sequences", "1")
    assert report["tasks_reused"] == 0  # task 0 is now drive 0001: rebuilt, not reused
    with ShardDataset(out) as ds:
        assert {ds[i]["key"].split("/")[0] for i in range(len(ds))} == {_drive(1)}

    # 2. without --max-sequences: task 0 is reused, task 1 (drive 0002) built
    report, _ = _same_as_fresh(capsys, pipeline, root, out, next(fresh))
    assert (report["tasks_reused"], report["n_triplets"]) == (1, 8)
    with ShardDataset(out) as ds:
        keys = [ds[i]["key"] for i in range(len(ds))]
    assert len(set(keys)) == len(keys) == 8

    # 3. masks: none -> masks.json -> another masks file
    masks = write_masks(tmp_path / "masks.json", root)
    report, _ = _same_as_fresh(capsys, pipeline, root, out, next(fresh), "--masks", str(masks))
    assert report["tasks_reused"] == 0
    with ShardDataset(out) as ds:
        assert all(len(ds[i]["instance_class"]) == 1 for i in range(len(ds)))
    other = json.loads(masks.read_text())
    for ann in other["annotations"]:
        ann["category_id"] = 1  # a person: dropped by the class rule
    (tmp_path / "masks2.json").write_text(json.dumps(other))
    report, _ = _same_as_fresh(capsys, pipeline, root, out, next(fresh),
                               "--masks", str(tmp_path / "masks2.json"))
    assert report["tasks_reused"] == 0
    with ShardDataset(out) as ds:
        assert all(len(ds[i]["instance_class"]) == 0 for i in range(len(ds)))

    # 4. masks dropped again; then one PNG of drive 0002 is broken and re-downloaded: only its
    #    task is rebuilt
    assert _same_as_fresh(capsys, pipeline, root, out, next(fresh))[0]["tasks_reused"] == 0
    png = root / "2011_09_26" / _drive(2) / "image_02" / "data" / "0000000003.png"
    good = png.read_bytes()
    png.write_bytes(good[:100])
    report, _ = _same_as_fresh(capsys, pipeline, root, out, next(fresh))
    assert report["tasks_reused"] == 1 and report["skipped_frames"] == 1
    png.write_bytes(good)
    report, err = _same_as_fresh(capsys, pipeline, root, out, next(fresh))
    assert report["tasks_reused"] == 1 and report["skipped_frames"] == 0
    assert "rebuilding shard-00001.h5: the input files" in err

    # 5. a PNG replaced by another of the same size and mtime: seen with --hash-inputs
    _build(capsys, pipeline, root, out, "--hash-inputs")
    st = png.stat()
    flipped = tmp_path / "flipped.png"
    write_png(flipped, np.ascontiguousarray(read_rgb(png)[:, ::-1]))
    assert flipped.stat().st_size == st.st_size  # random pixels: same compressed size
    shutil.copyfile(flipped, png)
    os.utime(png, ns=(st.st_atime_ns, st.st_mtime_ns))
    report, _ = _same_as_fresh(capsys, pipeline, root, out, next(fresh), "--hash-inputs")
    assert report["tasks_reused"] == 1

    # 6. another --root with the same drive names and other pixels
    root2 = make_raw_tree(tmp_path / "raw2", frames=6, seed=5, drive_number=1)
    make_raw_tree(root2, frames=6, seed=6, drive_number=2)
    report, _ = _same_as_fresh(capsys, pipeline, root2, out, next(fresh))
    assert report["tasks_reused"] == 0
    assert Manifest.read(out).identity["root"] == str(root2.resolve())


def test_rerun_with_fewer_sequences_removes_the_stale_shards(tmp_path, capsys, pipeline,
                                                             monkeypatch):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    root = make_raw_tree(tmp_path / "raw", frames=6, drive_number=1)
    make_raw_tree(root, frames=6, seed=1, drive_number=2)
    out = tmp_path / "out"
    _build(capsys, pipeline, root, out)
    report, _ = _same_as_fresh(capsys, pipeline, root, out, tmp_path / "fresh",
                               "--max-sequences", "1")
    assert report["tasks_reused"] == 1
    assert sorted(p.name for p in out.glob("shard-*")) == ["shard-00000.h5", "shard-00000.json"]


def test_rerun_with_another_option_is_refused_naming_it(tmp_path, capsys, pipeline):
    root = make_raw_tree(tmp_path / "raw", frames=6)
    out = tmp_path / "out"
    _build(capsys, pipeline, root, out)
    code = main(["build", "--split", str(pipeline), "--root", str(root), "--out", str(out),
                 "--egomotion", "vo", "-q"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert "another configuration" in err[0]
    assert "stage egomotion: source 'none' -> 'vo'" in err[0]


def test_rerun_after_a_kill_with_masks_added_is_not_half_masked(tmp_path, capsys, pipeline,
                                                                monkeypatch):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    root = make_raw_tree(tmp_path / "raw", frames=6, drive_number=1)
    make_raw_tree(root, frames=6, seed=1, drive_number=2)
    out = tmp_path / "out"
    _build(capsys, pipeline, root, out)
    (out / "shard-00001.h5").unlink()  # the kill: one task's shard never finished
    (out / "manifest.json").unlink()
    masks = write_masks(tmp_path / "masks.json", root)
    report, _ = _same_as_fresh(capsys, pipeline, root, out, tmp_path / "fresh", "--masks",
                               str(masks))
    assert report["tasks_reused"] == 0
