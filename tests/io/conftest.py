"""Fixtures that build small fake KITTI trees in tmp_path for the split-reader tests.

Images are empty files (the readers only list paths; pixels are decoded later) except where a
reader reads a PNG header (odometry takes the image size from the first left image).
"""

import numpy as np
import pytest
from .io_trees import projection, touch, write_cam_to_cam

from kitti_prep.io.calib import write_calib_file
from kitti_prep.io.images import write_png
from kitti_prep.io.poses import write_poses, write_timestamps


@pytest.fixture
def flow_tree(tmp_path):
    """A scene flow 2015 root with scenes 000000 and 000046 (training) and 000003 (testing)."""

    def build(scenes=(0, 46), testing=(3,), calib_in="data_scene_flow_calib", noc=True):
        root = tmp_path / "scene_flow"
        for subset, ids in (("training", scenes), ("testing", testing)):
            for n in ids:
                s = f"{n:06d}"
                for cam in ("image_2", "image_3"):
                    for i in (10, 11):
                        touch(root / "data_scene_flow" / subset / cam / f"{s}_{i}.png")
                    for i in range(21):
                        if subset == "training" and i in (10, 11):
                            continue  # the benchmark pair only in data_scene_flow
                        touch(root / "data_scene_flow_multiview" / subset / cam / f"{s}_{i:02d}.png")
                write_cam_to_cam(root / calib_in / subset / "calib_cam_to_cam" / f"{s}.txt")
                if subset == "training":
                    gt = ("disp_occ_0", "disp_occ_1", "flow_occ", "obj_map")
                    gt += ("disp_noc_0", "disp_noc_1", "flow_noc") if noc else ()
                    for name in gt:
                        touch(root / "data_scene_flow" / "training" / name / f"{s}_10.png")
        return root

    return build


@pytest.fixture
def raw_tree(tmp_path, shared_data):
    """A raw root with drive 2011_09_26_drive_0001_sync (frames 0..5, gap at 3) and the
    scene-flow drive 2011_09_26_drive_0005_sync (frames 0..2); real calib files and the real
    oxts packet of frame 0 (copied; the shared folder is read-only)."""

    def build(frames=(0, 1, 2, 4, 5), stamps=8, oxts=True, pose_calib=True):
        root = tmp_path / "raw"
        date = root / "2011_09_26"
        real = shared_data / "kitti_raw" / "2011_09_26"
        date.mkdir(parents=True)
        names = ["calib_cam_to_cam.txt"] + (["calib_velo_to_cam.txt", "calib_imu_to_velo.txt"] if pose_calib else [])
        for name in names:
            (date / name).write_bytes((real / name).read_bytes())
        for drive, ids in (("2011_09_26_drive_0001_sync", frames), ("2011_09_26_drive_0005_sync", (0, 1, 2))):
            d = date / drive
            for cam in ("image_02", "image_03"):
                (d / cam / "data").mkdir(parents=True)
                for i in ids:
                    touch(d / cam / "data" / f"{i:010d}.png")
            start = 1317042145961661696
            write_timestamps(d / "image_02" / "timestamps.txt", start + np.arange(stamps, dtype=np.int64) * 103_000_000)
            if oxts:
                packet = (real / "2011_09_26_drive_0001_sync" / "oxts" / "data" / "0000000000.txt").read_text()
                (d / "oxts" / "data").mkdir(parents=True)
                (d / "oxts" / "timestamps.txt").write_bytes((d / "image_02" / "timestamps.txt").read_bytes())
                lat = float(packet.split()[0])
                for i in ids:
                    fields = packet.split()
                    fields[0] = repr(lat + i * 1e-5)  # move north by about 1.1 m per frame
                    (d / "oxts" / "data" / f"{i:010d}.txt").write_text(" ".join(fields) + "\n")
        return root

    return build


@pytest.fixture
def odometry_tree(tmp_path):
    """An odometry root with sequence 03 (colour and grey, frames 0..3), poses and times."""

    def build(colour=True, grey=True, frames=4, times=True, poses=True, size=(6, 10)):
        root = tmp_path / "odometry"
        seq = root / "sequences" / "03"
        cams = ((2, 3) if colour else ()) + ((0, 1) if grey else ())
        for cam in cams:
            for i in range(frames):
                shape = size + (3,) if cam >= 2 else size
                write_png(seq / f"image_{cam}" / f"{i:06d}.png", np.zeros(shape, np.uint8))
        write_calib_file(seq / "calib.txt", {
            "P0": projection((0, 0, 0)), "P1": projection((-0.54, 0, 0)),
            "P2": projection((0.06, -0.0004, 0.0027)), "P3": projection((-0.47, 0, 0.0027)),
        })
        if times:
            (seq / "times.txt").write_text("".join(f"{0.1036 * i:e}\n" for i in range(frames)))
        if poses:
            T = np.tile(np.eye(4), (frames, 1, 1))
            for i in range(frames):  # drive forward while turning about the camera's y axis
                a = 0.05 * i
                T[i, :3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
                T[i, :3, 3] = (0.3 * i, 0.01 * i, 1.2 * i)
            write_poses(root / "poses" / "03.txt", T)
        return root

    return build
