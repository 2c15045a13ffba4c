"""KITTI tracking labels (``label_02``) and calibration (``calib``).

The tree (training; testing has no ``label_02``)::

    <root>/training/
        image_02/SSSS/NNNNNN.png     left colour images (only the size is needed here)
        calib/SSSS.txt               P0:..P3: (3x4), R_rect / R0_rect (3x3), Tr_velo_cam /
                                     Tr_velo_to_cam, Tr_imu_velo / Tr_imu_to_velo (3x4)
        label_02/SSSS.txt            one object per line, 17 columns (+ score in results)

Label columns: frame, track id (-1 for DontCare), type, truncated (float; 2 = ignored), occluded
(0..3), alpha, bbox left top right bottom (pixels, image_02), dimensions **h w l** (m), location
x y z (m, rect cam 0, the **bottom centre** of the box; y points down), rotation_y (rad), [score].
DontCare rows are recognised by their type, never by their sentinel values. The calibration keys
appear with a colon (``P2:``, ``R0_rect:``) or without (``R_rect``, ``Tr_velo_cam``); both are
read and mapped to the canonical names ``P0..P3``, ``R_rect``, ``Tr_velo_cam``, ``Tr_imu_velo``.
The labels live in rect cam 0, so ``pixel ~ P2 @ [X; 1]`` projects them into image_02.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kitti_prep.errors import CalibrationError, CorruptFileError, DataLayoutError

RIGID_TYPES = ("Car", "Van", "Truck")
"""Label types that are rigid vehicles (the objects whose motion is evaluated)."""

_CALIB_ALIASES = {
    "R0_rect": "R_rect", "R_rect": "R_rect",
    "Tr_velo_to_cam": "Tr_velo_cam", "Tr_velo_cam": "Tr_velo_cam",
    "Tr_imu_to_velo": "Tr_imu_velo", "Tr_imu_velo": "Tr_imu_velo",
    "P0": "P0", "P1": "P1", "P2": "P2", "P3": "P3",
}
_CALIB_SHAPES = {"P0": (3, 4), "P1": (3, 4), "P2": (3, 4), "P3": (3, 4), "R_rect": (3, 3),
                 "Tr_velo_cam": (3, 4), "Tr_imu_velo": (3, 4)}


@dataclass(frozen=True)
class TrackingLabel:
    """One labelled object in one frame of a tracking sequence.

    Attributes:
        frame: frame index in the sequence (0-based).
        track_id: object id, unique within the sequence; -1 for DontCare.
        type: ``Car``, ``Van``, ``Truck``, ``Pedestrian``, ..., ``DontCare``.
        truncated: truncation (float; 2 marks an object to ignore).
        occluded: 0 visible, 1 partly, 2 largely occluded, 3 unknown.
        alpha: observation angle, radians.
        bbox: 2D box ``(left, top, right, bottom)`` in image_02 pixels, shape (4,), float64.
        dimensions: ``(h, w, l)`` metres, shape (3,), float64.
        location: bottom centre ``(x, y, z)`` in rect cam 0, metres, shape (3,), float64.
        rotation_y: yaw about the camera y axis, radians (0: length along +x).
        score: detection score (results files only), else None.
    """

    frame: int
    track_id: int
    type: str
    truncated: float
    occluded: int
    alpha: float
    bbox: np.ndarray
    dimensions: np.ndarray
    location: np.ndarray
    rotation_y: float
    score: float | None = None

    @property
    def dont_care(self) -> bool:
        return self.type == "DontCare"


def label_path(root: str | Path, sequence: str, split: str = "training") -> Path:
    """``<root>/<split>/label_02/<SSSS>.txt``."""
    return Path(root) / split / "label_02" / f"{sequence}.txt"


def calib_path(root: str | Path, sequence: str, split: str = "training") -> Path:
    """``<root>/<split>/calib/<SSSS>.txt``."""
    return Path(root) / split / "calib" / f"{sequence}.txt"


def image_path(root: str | Path, sequence: str, frame: int, split: str = "training") -> Path:
    """``<root>/<split>/image_02/<SSSS>/<NNNNNN>.png``."""
    return Path(root) / split / "image_02" / sequence / f"{frame:06d}.png"


def preflight(root: str | Path, sequence: str, split: str = "training") -> None:
    """Check that a tracking sequence has its labels and calibration.

    Args:
        root: tracking root (holds ``training/``).
        sequence: 4-digit sequence id, e.g. ``"0001"``.
        split: ``"training"`` (labels exist only there).

    Raises:
        DataLayoutError: naming every missing file.
    """
    needed = (label_path(root, sequence, split), calib_path(root, sequence, split))
    missing = [str(p) for p in needed if not p.is_file()]
    if missing:
        raise DataLayoutError(f"KITTI tracking sequence {sequence} is incomplete under {root}: "
                              f"missing {', '.join(missing)} (expected the data_tracking_label_2 "
                              f"and data_tracking_calib archives unpacked there)")


def read_tracking_labels(path: str | Path, keep_dont_care: bool = True) -> list[TrackingLabel]:
    """Read a ``label_02/SSSS.txt`` file (17 columns, or 18 with a score).

    Args:
        path: the label file.
        keep_dont_care: keep ``DontCare`` rows (their 3D fields are sentinels).

    Returns:
        Labels in file order.

    Raises:
        DataLayoutError: the file does not exist.
        CorruptFileError: a line has the wrong number of columns or a non-numeric field
            (the message names the file and the line).
    """
    path = Path(path)
    if not path.is_file():
        raise DataLayoutError(f"tracking label file {path} not found")
    out = []
    for n, line in enumerate(path.read_text().splitlines(), start=1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) not in (17, 18):
            raise CorruptFileError(f"tracking label file {path} line {n} has {len(parts)} columns, "
                                   f"expected 17 (or 18 with a score)")
        try:
            nums = [float(x) for x in parts[3:]]
            frame, track = int(parts[0]), int(parts[1])
        except ValueError as exc:
            raise CorruptFileError(f"tracking label file {path} line {n}: {exc}") from None
        label = TrackingLabel(
            frame=frame, track_id=track, type=parts[2], truncated=nums[0], occluded=int(nums[1]),
            alpha=nums[2], bbox=np.array(nums[3:7]), dimensions=np.array(nums[7:10]),
            location=np.array(nums[10:13]), rotation_y=nums[13],
            score=nums[14] if len(nums) == 15 else None)
        if keep_dont_care or not label.dont_care:
            out.append(label)
    return out


def format_tracking_label(label: TrackingLabel) -> str:
    """One ``label_02`` text line (no newline) of ``label``: the 17 columns, floats with 6
    decimals, and the score as an 18th column when it is not None. :func:`read_tracking_labels`
    reads it back."""
    nums = [label.alpha, *label.bbox, *label.dimensions, *label.location, label.rotation_y]
    if label.score is not None:
        nums.append(label.score)
    return (f"{label.frame} {label.track_id} {label.type} {label.truncated:.6f} {label.occluded} "
            + " ".join(f"{float(v):.6f}" for v in nums))


def labels_by_frame(labels: list[TrackingLabel]) -> dict[int, list[TrackingLabel]]:
    """Group labels by frame index."""
    out: dict[int, list[TrackingLabel]] = {}
    for label in labels:
        out.setdefault(label.frame, []).append(label)
    return out


def read_tracking_calib(path: str | Path) -> dict[str, np.ndarray]:
    """Read a tracking ``calib/SSSS.txt``, with or without colons after the keys.

    Args:
        path: the calibration file.

    Returns:
        ``P0``..``P3`` (3, 4), ``R_rect`` (3, 3), ``Tr_velo_cam`` and ``Tr_imu_velo`` (3, 4), all
        float64, under these canonical names whatever spelling the file uses (``R0_rect``,
        ``Tr_velo_to_cam``, ...). Keys not in the file are absent.

    Raises:
        DataLayoutError: the file does not exist.
        CorruptFileError: a key occurs twice or the file is not text.
        CalibrationError: ``P2`` is missing, or a known key has the wrong number of values.
    """
    from kitti_prep.io.calib import read_calib_file

    path = Path(path)
    if not path.is_file():
        raise DataLayoutError(f"tracking calibration file {path} not found")
    out: dict[str, np.ndarray] = {}
    for name, values in read_calib_file(path).items():  # colon or space after the key
        key = _CALIB_ALIASES.get(name)
        if key is None:
            continue
        shape = _CALIB_SHAPES[key]
        if values.size != shape[0] * shape[1]:
            raise CalibrationError(f"tracking calibration file {path}: {name} has "
                                   f"{values.size} values, expected {shape[0] * shape[1]}")
        out[key] = values.reshape(shape)
    if "P2" not in out:
        raise CalibrationError(f"tracking calibration file {path} has no P2 line (the projection "
                               f"of the left colour camera that the labels are drawn in)")
    return out
