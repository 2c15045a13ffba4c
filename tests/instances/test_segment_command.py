"""``kitti-prep segment``'s frame listing (no torch needed)."""

from __future__ import annotations

import numpy as np

from kitti_prep.commands import segment
from kitti_prep.io.calib import write_calib_file
from kitti_prep.io.images import write_png
from kitti_prep.sample import FrameSpec, SequenceSpec, StereoCalib


def test_list_images_gives_split_relative_left_images(tmp_path):
    seq = tmp_path / "sequences" / "04"
    for cam in (2, 3):
        for i in range(3):
            write_png(seq / f"image_{cam}" / f"{i:06d}.png", np.zeros((20, 40, 3), np.uint8))
    P = np.array([[50.0, 0, 20, 0], [0, 50, 10, 0], [0, 0, 1, 0]])
    P3 = P.copy()
    P3[0, 3] = -50 * 0.54
    write_calib_file(seq / "calib.txt", {"P0": P, "P1": P3, "P2": P, "P3": P3})
    items = segment.list_images("odometry", str(tmp_path))
    assert [rel for rel, _ in items] == [f"sequences/04/image_2/{i:06d}.png" for i in range(3)]
    assert all((tmp_path / rel).resolve() == (tmp_path / path).resolve() for rel, path in items)


def test_list_images_keeps_only_frames_around_fixed_triplet_centres(monkeypatch, tmp_path):
    calib = StereoCalib(K=np.eye(3), baseline=0.5, size=(10, 10))
    frames = tuple(FrameSpec(index=i, left_path=str(tmp_path / f"{i:02d}.png"), right_path="",
                             rel_path=f"scene/{i:02d}.png") for i in range(21))
    spec = SequenceSpec("000000", "000000", calib, frames, triplet_centres=(10,))
    monkeypatch.setattr("kitti_prep.build.planning.list_sequences", lambda config, root: [spec])
    items = segment.list_images("flow2015", str(tmp_path))
    assert [rel for rel, _ in items] == ["scene/09.png", "scene/10.png", "scene/11.png"]
