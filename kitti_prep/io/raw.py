"""KITTI raw synced drives: split ``raw``.

The split root holds the unpacked ``<date>_calib.zip`` and ``<date>_drive_NNNN_sync.zip``
archives::

    root/
      2011_09_26/
        calib_cam_to_cam.txt                  P_rect_02/03, S_rect_02 (required)
        calib_velo_to_cam.txt                 needed for ground-truth poses
        calib_imu_to_velo.txt                 needed for ground-truth poses
        2011_09_26_drive_0001_sync/
          image_02/data/0000000000.png ...    left colour (10-digit frame numbers)
          image_02/timestamps.txt             one line per frame number (required)
          image_03/data/0000000000.png ...    right colour
          oxts/data/0000000000.txt ...        GPS/IMU packets (optional: poses)
        2011_09_26_drive_0002_sync/ ...
      2011_09_28/ ...

Frame numbers missing from ``image_02/data`` and ``image_03/data`` alike are gaps; a left image
without its right partner (or the reverse) is a missing file.

Ground-truth pose of a frame, when its oxts packet and the two rigid calibrations exist:
``T_world_cam2 = T_world_imu @ inv(T_cam2_imu)`` with ``T_world_imu`` from pykitti's
``load_oxts_packets_and_poses`` (world: x east, y north, z up, origin at the IMU position of the
first frame read, as pykitti does with ``frames=``; Mercator scale from that packet) and
``T_cam2_imu = [I | t_2] @ R_rect_00 @ T_cam0unrect_velo @ T_velo_imu`` with the exact
``t_2 = K^-1 P_rect_02[:, 3]`` (pykitti keeps only its x part).

The 29 raw drives behind the scene flow 2015 training scenes (``train_mapping.txt``) are left out
by default, so that a model trained on ``raw`` has not seen the ``flow2015`` evaluation frames;
:func:`leakage_report` says what was left out.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from kitti_prep.errors import CorruptFileError, DataLayoutError
from kitti_prep.io._layout import (
    Missing,
    check_max_frames,
    check_root,
    numbered_files,
    select,
    stereo_frames,
)
from kitti_prep.io._text import read_text_lines
from kitti_prep.io.calib import calib_matrix, camera_translation, raw_stereo_calib, read_calib_file
from kitti_prep.io.poses import read_timestamps
from kitti_prep.sample import FrameSpec, SequenceSpec

__all__ = ["FLOW2015_DRIVES", "leakage_report", "oxts_poses", "preflight", "sequences"]

_DRIVES_0926 = (5, 9, 11, 13, 14, 15, 17, 18, 19, 22, 27, 28, 29, 32, 36, 46, 51, 56, 57, 59, 70,
                84, 96, 101, 104)
FLOW2015_DRIVES = tuple([f"2011_09_26_drive_{n:04d}" for n in _DRIVES_0926] + [
    "2011_09_28_drive_0002", "2011_09_29_drive_0004", "2011_09_29_drive_0071",
    "2011_10_03_drive_0047",
])
"""The 29 raw drives (without ``_sync``) that the 142 mapped scene flow 2015 training scenes come
from (devkit ``mapping/train_mapping.txt``; docs/kitti_formats.md §3.3)."""

_DATE = re.compile(r"\d{4}_\d{2}_\d{2}")
_FRAME_PNG = r"(\d{10})\.png"
_FRAME_TXT = r"(\d{10})\.txt"


def _drive_key(name: str) -> str:
    return name[: -len("_sync")] if name.endswith("_sync") else name


def _normalise(name) -> str:
    name = str(name)
    return name if name.endswith("_sync") else name + "_sync"


def _find_drives(root: Path) -> dict[str, Path]:
    """``{drive folder name: path}`` of every ``<date>/<date>_drive_NNNN_sync`` under root."""
    drives: dict[str, Path] = {}
    for date_dir in sorted(p for p in root.iterdir() if p.is_dir() and _DATE.fullmatch(p.name)):
        pattern = re.compile(re.escape(date_dir.name) + r"_drive_\d{4}_sync")
        for drive in sorted(date_dir.iterdir()):
            if drive.is_dir() and pattern.fullmatch(drive.name):
                drives[drive.name] = drive
    return drives


def _selected_drives(
    root: Path, wanted, exclude_flow2015: bool
) -> tuple[dict[str, Path], dict[str, Path]]:
    """(kept drives, excluded scene-flow drives), both ``{name: path}``."""
    found = _find_drives(root)
    missing = Missing("raw", root)
    if not found:
        missing.add(root / "<date>" / "<date>_drive_NNNN_sync", "no drive found", folder=True)
        missing.raise_if_any()
    names = select(found, wanted, "raw", root, _normalise)
    flow = set(FLOW2015_DRIVES)
    kept = {n: found[n] for n in names if not (exclude_flow2015 and _drive_key(n) in flow)}
    excluded = {n: found[n] for n in names if exclude_flow2015 and _drive_key(n) in flow}
    return kept, excluded


def _usable_drives(root: Path, wanted, exclude_flow2015: bool) -> dict[str, Path]:
    kept, excluded = _selected_drives(root, wanted, exclude_flow2015)
    if not kept:
        raise DataLayoutError(
            f"raw tree under {root}: every selected drive ({len(excluded)}) is one of the scene flow "
            "2015 drives, which are excluded; add other drives or set exclude_flow2015 = false"
        )
    return kept


def _scan_drive(missing: Missing, drive: Path) -> dict[int, tuple[Path, Path]]:
    date_dir = drive.parent
    missing.require_file(date_dir / "calib_cam_to_cam.txt", f"{date_dir.name}_calib.zip")
    left_dir, right_dir = drive / "image_02" / "data", drive / "image_03" / "data"
    missing.require_file(drive / "image_02" / "timestamps.txt", f"{drive.name}.zip")
    return stereo_frames(missing, left_dir, right_dir, f"{drive.name}.zip", _FRAME_PNG, 10)


def preflight(
    root: str | os.PathLike, sequences: Iterable[str] | None = None, exclude_flow2015: bool = True
) -> list[str]:
    """Check the ``raw`` tree before any work (see the module docstring for the tree).

    Args:
        root: the split root (holds the ``<date>/`` folders).
        sequences: drive names to check (``"2011_09_26_drive_0001_sync"``, ``_sync`` optional);
            None checks every drive found.
        exclude_flow2015: skip the 29 scene flow 2015 drives (they are not checked).

    Returns:
        The drive names that :func:`sequences` will read, sorted.

    Raises:
        DataLayoutError: naming every missing file and folder (the first 10 and the count): the
            date's ``calib_cam_to_cam.txt``, ``image_02/data``, ``image_03/data``,
            ``image_02/timestamps.txt`` and images without their stereo partner; a requested
            drive that does not exist; or no drive left after the exclusion.
    """
    root = check_root("raw", root)
    kept = _usable_drives(root, sequences, exclude_flow2015)
    missing = Missing("raw", root)
    for drive in kept.values():
        _scan_drive(missing, drive)
    missing.raise_if_any()
    return list(kept)


def _oxts_file_ok(path: Path) -> bool:
    lines = [line for line in read_text_lines(path, "oxts file") if line.strip()]
    if len(lines) != 1:
        raise CorruptFileError(f"oxts file {path} has {len(lines)} lines, expected one packet")
    fields = lines[0].split()
    if len(fields) != 30:
        raise CorruptFileError(
            f"oxts file {path} has {len(fields)} values, expected 30 (see oxts/dataformat.txt)"
        )
    try:
        values = [float(x) for x in fields]
    except ValueError:
        raise CorruptFileError(f"oxts file {path} holds something that is not a number") from None
    if not np.isfinite(values).all():
        raise CorruptFileError(f"oxts file {path} holds NaN or infinite values")
    return True


def _rigid(path: Path) -> np.ndarray:
    calib = read_calib_file(path)
    T = np.eye(4)
    T[:3, :3] = calib_matrix(calib, "R", path, "rigid transform", shape=(3, 3))
    T[:3, 3] = calib_matrix(calib, "T", path, "rigid transform", shape=(1, 3)).ravel()
    return T


def _T_cam2_imu(date_dir: Path) -> np.ndarray:
    cam_path = date_dir / "calib_cam_to_cam.txt"
    cam = read_calib_file(cam_path)
    R_rect = np.eye(4)
    R_rect[:3, :3] = calib_matrix(cam, "R_rect_00", cam_path, "poses", shape=(3, 3))
    T_cam2_cam0rect = np.eye(4)
    T_cam2_cam0rect[:3, 3] = camera_translation(calib_matrix(cam, "P_rect_02", cam_path, "left camera"))
    T_cam0unrect_velo = _rigid(date_dir / "calib_velo_to_cam.txt")
    T_velo_imu = _rigid(date_dir / "calib_imu_to_velo.txt")
    return T_cam2_cam0rect @ R_rect @ T_cam0unrect_velo @ T_velo_imu


def oxts_poses(
    drive: str | os.PathLike, indices: Iterable[int] | None = None
) -> dict[int, np.ndarray]:
    """Ground-truth ``T_world_cam2`` of a raw drive's frames from its oxts packets.

    Args:
        drive: the ``<date>_drive_NNNN_sync`` folder; its date folder must hold
            ``calib_cam_to_cam.txt``, ``calib_velo_to_cam.txt`` and ``calib_imu_to_velo.txt``.
        indices: frame numbers wanted; None = every packet in ``oxts/data``.

    Returns:
        ``{frame: T_world_cam2}``, each (4, 4) float64, metres, for the wanted frames that have a
        packet (see the module docstring for the world frame). Empty when ``oxts/data`` is absent.

    Raises:
        DataLayoutError: a rigid calibration file is missing.
        CorruptFileError: an oxts file is not one line of 30 finite numbers.
        CalibrationError: a calibration key is missing or malformed.
    """
    import pykitti.utils

    drive = Path(drive)
    packets = numbered_files(drive / "oxts" / "data", _FRAME_TXT)
    if indices is not None:
        wanted = set(indices)
        packets = {i: p for i, p in packets.items() if i in wanted}
    if not packets:
        return {}
    for path in packets.values():
        _oxts_file_ok(path)
    T_imu_cam2 = np.linalg.inv(_T_cam2_imu(drive.parent))
    oxts = pykitti.utils.load_oxts_packets_and_poses([str(p) for p in packets.values()])
    return {i: data.T_w_imu @ T_imu_cam2 for i, data in zip(packets, oxts)}


def _has_pose_calib(date_dir: Path) -> bool:
    names = ("calib_velo_to_cam.txt", "calib_imu_to_velo.txt")
    return all((date_dir / name).is_file() for name in names)


def sequences(
    root: str | os.PathLike,
    sequences: Iterable[str] | None = None,
    exclude_flow2015: bool = True,
    max_frames: int | None = None,
    max_sequences: int | None = None,
    poses: bool = True,
) -> list[SequenceSpec]:
    """List the raw drives as sequences of frames (paths only).

    Args:
        root: the split root.
        sequences: drive names to keep (``_sync`` optional); None keeps every drive found.
        exclude_flow2015: leave out the 29 scene flow 2015 drives (:data:`FLOW2015_DRIVES`).
        max_frames: keep at most this many frames per drive (the lowest frame numbers).
        max_sequences: keep at most this many drives (in name order).
        poses: attach ground-truth ``T_world_cam2`` from oxts where the packets and the rigid
            calibrations exist (frames without stay None).

    Returns:
        One :class:`SequenceSpec` per drive: ``sequence`` = ``group`` = the drive folder name,
        calibration of cam 2/3 from the date's ``calib_cam_to_cam.txt``, frames sorted by number
        with gaps kept, ``timestamp_ns`` from ``image_02/timestamps.txt``, ``rel_path`` relative
        to ``root``.

    Raises:
        DataLayoutError: the tree is incomplete (see :func:`preflight`).
        CorruptFileError: a timestamp file with fewer lines than the frames need, a malformed
            timestamp or oxts packet.
        CalibrationError: a calibration key is missing or malformed.
        ConfigError: bad ``max_frames`` / ``max_sequences``.
    """
    max_frames = check_max_frames(max_frames)
    max_sequences = check_max_frames(max_sequences)
    root = check_root("raw", root)
    kept = _usable_drives(root, sequences, exclude_flow2015)
    missing = Missing("raw", root)
    scanned = {name: _scan_drive(missing, drive) for name, drive in kept.items()}
    missing.raise_if_any()
    calibs: dict[Path, object] = {}
    specs = []
    for name in list(kept)[:max_sequences]:
        drive = kept[name]
        pairs = dict(list(scanned[name].items())[:max_frames])
        date_dir = drive.parent
        if date_dir not in calibs:
            calibs[date_dir] = raw_stereo_calib(date_dir / "calib_cam_to_cam.txt", cams=(2, 3))
        stamps_path = drive / "image_02" / "timestamps.txt"
        stamps = read_timestamps(stamps_path)
        if pairs and max(pairs) >= len(stamps):
            raise CorruptFileError(
                f"timestamp file {stamps_path} has {len(stamps)} lines but the drive has frame "
                f"{max(pairs)} (line {max(pairs) + 1} needed)"
            )
        frame_poses = oxts_poses(drive, pairs) if poses and _has_pose_calib(date_dir) else {}
        frames = tuple(
            FrameSpec(
                index=i,
                left_path=str(left),
                right_path=str(right),
                timestamp_ns=int(stamps[i]),
                pose=frame_poses.get(i),
                rel_path=left.relative_to(root).as_posix(),
            )
            for i, (left, right) in pairs.items()
        )
        specs.append(SequenceSpec(sequence=name, group=name, calib=calibs[date_dir], frames=frames))
    return specs


def leakage_report(root: str | os.PathLike, sequences: Iterable[str] | None = None) -> dict:
    """Say which scene flow 2015 drives the ``raw`` split leaves out, and how many frames.

    Args:
        root: the split root.
        sequences: the drive filter given to :func:`sequences`, or None.

    Returns:
        ``{"flow2015_drives": 29, "excluded_drives": {name: frames}, "excluded_frames": int,
        "kept_drives": int, "kept_frames": int}``; frames are counted in ``image_02/data``.
    """
    root = check_root("raw", root)
    kept, excluded = _selected_drives(root, sequences, exclude_flow2015=True)

    def count(drive: Path) -> int:
        return len(numbered_files(drive / "image_02" / "data", _FRAME_PNG))

    excluded_counts = {name: count(path) for name, path in excluded.items()}
    return {
        "flow2015_drives": len(FLOW2015_DRIVES),
        "excluded_drives": excluded_counts,
        "excluded_frames": sum(excluded_counts.values()),
        "kept_drives": len(kept),
        "kept_frames": sum(count(path) for path in kept.values()),
    }
