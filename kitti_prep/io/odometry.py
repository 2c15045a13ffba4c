"""KITTI odometry sequences: split ``odometry``.

The split root holds the unpacked ``data_odometry_color.zip`` and/or ``data_odometry_gray.zip``,
``data_odometry_calib.zip`` (unpacked last: its ``calib.txt`` and ``times.txt`` replace those of
the image archives) and ``data_odometry_poses.zip``::

    root/
      sequences/
        06/
          image_2/000000.png ...     left colour  (used when image_2 and image_3 both exist)
          image_3/000000.png ...     right colour
          image_0/000000.png ...     left grey    (used otherwise)
          image_1/000000.png ...     right grey
          calib.txt                  P0..P3 (required: P2/P3 for colour, P0/P1 for grey)
          times.txt                  seconds since the start (optional)
      poses/
        06.txt                       ground truth of cam 0, sequences 00-10 (optional)

Images: 6-digit frame numbers; a number missing from both cameras is a gap, a left image without
its right partner (or the reverse) is a missing file.

Poses: row i of ``poses/NN.txt`` is ``T_cam0(0)_cam0(i)``. For grey frames the pose is that row;
for colour frames it is ``T_cam2(0)_cam2(i) = T_cam2_cam0 @ row_i @ inv(T_cam2_cam0)`` with
``T_cam2_cam0 = [I | t_2]``, ``t_2 = K^-1 P2[:, 3]`` (docs/kitti_formats.md §2.4). Timestamps are
``round(times[i] * 1e9)`` ns, or None without ``times.txt``.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from kitti_prep.errors import ConfigError, CorruptFileError
from kitti_prep.io._layout import (
    Missing,
    check_max_frames,
    check_root,
    select,
    stereo_frames,
)
from kitti_prep.io.calib import calib_matrix, camera_translation, odometry_stereo_calib, read_calib_file
from kitti_prep.io.images import png_size
from kitti_prep.io.poses import read_poses, read_times
from kitti_prep.sample import FrameSpec, SequenceSpec

__all__ = ["preflight", "sequences"]

_SEQUENCE = re.compile(r"\d{2}")
_FRAME_PNG = r"(\d{6})\.png"
IMAGES = ("auto", "color", "gray")


def _normalise(value) -> str:
    text = str(value)
    return f"{int(text):02d}" if text.isdigit() else text


def _cameras(seq_dir: Path, images: str) -> tuple[int, int]:
    if images == "color":
        return 2, 3
    if images == "gray":
        return 0, 1
    if (seq_dir / "image_2").is_dir() and (seq_dir / "image_3").is_dir():
        return 2, 3
    return 0, 1


def _check_images(images) -> str:
    if images not in IMAGES:
        raise ConfigError(f"images must be one of {list(IMAGES)}, got {images!r}")
    return images


def _find_sequences(root: Path, wanted) -> list[str]:
    missing = Missing("odometry", root)
    seq_root = root / "sequences"
    if not missing.require_dir(seq_root, "data_odometry_gray.zip or data_odometry_color.zip"):
        missing.raise_if_any()
    found = sorted(p.name for p in seq_root.iterdir() if p.is_dir() and _SEQUENCE.fullmatch(p.name))
    if not found:
        missing.add(seq_root / "NN", "no sequence found", folder=True)
        missing.raise_if_any()
    return select(found, wanted, "odometry", root, _normalise)


def _scan_sequence(missing: Missing, seq_dir: Path, images: str) -> dict[int, tuple[Path, Path]]:
    left_cam, right_cam = _cameras(seq_dir, images)
    archive = "data_odometry_color.zip" if left_cam == 2 else "data_odometry_gray.zip"
    left_dir, right_dir = seq_dir / f"image_{left_cam}", seq_dir / f"image_{right_cam}"
    missing.require_file(seq_dir / "calib.txt", "data_odometry_calib.zip")
    return stereo_frames(missing, left_dir, right_dir, archive, _FRAME_PNG, 6)


def preflight(
    root: str | os.PathLike, sequences: Iterable[str] | None = None, images: str = "auto"
) -> list[str]:
    """Check the ``odometry`` tree before any work (see the module docstring for the tree).

    Args:
        root: the split root (holds ``sequences/`` and ``poses/``).
        sequences: sequence ids to check (``"06"`` or 6); None checks all.
        images: ``"auto"`` (colour when ``image_2`` and ``image_3`` exist, else grey),
            ``"color"`` or ``"gray"``.

    Returns:
        The sequence ids found, sorted.

    Raises:
        DataLayoutError: naming every missing file and folder (image folders, images without
            their stereo partner, ``calib.txt``), or a requested sequence that does not exist.
        ConfigError: bad ``images``.
    """
    images = _check_images(images)
    root = check_root("odometry", root)
    ids = _find_sequences(root, sequences)
    missing = Missing("odometry", root)
    for seq in ids:
        _scan_sequence(missing, root / "sequences" / seq, images)
    missing.raise_if_any()
    return ids


def _camera_poses(poses_path: Path, calib_path: Path, left_cam: int, needed: int) -> np.ndarray:
    poses = read_poses(poses_path)
    if len(poses) < needed:
        raise CorruptFileError(
            f"pose file {poses_path} has {len(poses)} poses but the sequence has frame "
            f"{needed - 1} (line {needed} needed)"
        )
    if left_cam == 0:
        return poses
    calib = read_calib_file(calib_path)
    T_cam_cam0 = np.eye(4)
    P_left = calib_matrix(calib, f"P{left_cam}", calib_path, "left camera")
    T_cam_cam0[:3, 3] = camera_translation(P_left)
    return T_cam_cam0 @ poses @ np.linalg.inv(T_cam_cam0)


def sequences(
    root: str | os.PathLike,
    sequences: Iterable[str] | None = None,
    images: str = "auto",
    max_frames: int | None = None,
    max_sequences: int | None = None,
) -> list[SequenceSpec]:
    """List the odometry sequences as sequences of frames (paths only).

    Args:
        root: the split root.
        sequences: sequence ids to keep (``"06"`` or 6); None keeps all.
        images: ``"auto"``, ``"color"`` or ``"gray"`` (see :func:`preflight`).
        max_frames: keep at most this many frames per sequence (the lowest frame numbers).
        max_sequences: keep at most this many sequences (in id order).

    Returns:
        One :class:`SequenceSpec` per sequence: ``sequence`` = ``group`` = ``"NN"``, ``grey``
        True for cam 0/1, calibration from ``calib.txt`` with the size of the first left image,
        frames with ``timestamp_ns`` (None without ``times.txt``), ``pose`` = ``T_world_cam`` of
        the left camera used (None without ``poses/NN.txt``), ``rel_path`` relative to ``root``.

    Raises:
        DataLayoutError: the tree is incomplete (see :func:`preflight`).
        CorruptFileError: ``times.txt`` or ``poses/NN.txt`` malformed or shorter than the frames
            need; the first image not a PNG.
        CalibrationError: ``calib.txt`` lacks the needed ``P`` lines or they make no sense.
        ConfigError: bad options.
    """
    images = _check_images(images)
    max_frames = check_max_frames(max_frames)
    max_sequences = check_max_frames(max_sequences)
    root = check_root("odometry", root)
    ids = _find_sequences(root, sequences)
    missing = Missing("odometry", root)
    scanned = {seq: _scan_sequence(missing, root / "sequences" / seq, images) for seq in ids}
    missing.raise_if_any()
    specs = []
    for seq in ids[:max_sequences]:
        seq_dir = root / "sequences" / seq
        left_cam, right_cam = _cameras(seq_dir, images)
        pairs = dict(list(scanned[seq].items())[:max_frames])
        first_left = next(iter(scanned[seq].values()))[0]
        calib_path = seq_dir / "calib.txt"
        calib = odometry_stereo_calib(
            calib_path, cams=(left_cam, right_cam), size=png_size(first_left)
        )
        last = max(pairs) + 1
        stamps = None
        if (seq_dir / "times.txt").is_file():
            times = read_times(seq_dir / "times.txt")
            if len(times) < last:
                raise CorruptFileError(
                    f"times file {seq_dir / 'times.txt'} has {len(times)} lines but the "
                    f"sequence has frame {last - 1} (line {last} needed)"
                )
            stamps = np.round(times * 1e9).astype(np.int64)
        poses_path = root / "poses" / f"{seq}.txt"
        poses = None
        if poses_path.is_file():
            poses = _camera_poses(poses_path, calib_path, left_cam, last)
        frames = tuple(
            FrameSpec(
                index=i,
                left_path=str(left),
                right_path=str(right),
                timestamp_ns=None if stamps is None else int(stamps[i]),
                pose=None if poses is None else poses[i],
                rel_path=left.relative_to(root).as_posix(),
            )
            for i, (left, right) in pairs.items()
        )
        specs.append(SequenceSpec(
            sequence=seq, group=seq, calib=calib, frames=frames, grey=left_cam == 0
        ))
    return specs
