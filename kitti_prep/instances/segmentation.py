"""One instance's segmentation in COCO's encodings, via pycocotools: compressed RLE (``counts`` a
string or bytes), uncompressed RLE (``counts`` a list of ints) or polygons (flat
``[x0, y0, x1, y1, ...]`` lists), to and from a (H, W) bool mask (docs/kitti_formats.md §6).

Each check names the annotation (``where``) and what is wrong with it, so that a bad file is
refused with one line. The files that hold segmentations are read by
:mod:`kitti_prep.instances.coco_parse` and :class:`kitti_prep.instances.coco.MaskIndex`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import pycocotools.mask as mask_utils

from kitti_prep.errors import MaskError


def encode_mask(mask: np.ndarray) -> dict[str, Any]:
    """Encode a binary mask as compressed RLE with ``counts`` as str (JSON-ready).

    Args:
        mask: shape (H, W), bool or integer (non-zero = inside).

    Returns:
        ``{"size": [H, W], "counts": str}`` as pycocotools writes it.

    Raises:
        MaskError: ``mask`` is not 2-D.
    """
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise MaskError(f"a mask must have shape (H, W), got {mask.shape}")
    rle = mask_utils.encode(np.asfortranarray((mask != 0).astype(np.uint8)))
    return {"size": [int(rle["size"][0]), int(rle["size"][1])], "counts": rle["counts"].decode("ascii")}


def _counts_from_string(counts: bytes) -> np.ndarray | None:
    """Run lengths of a compressed COCO RLE string, or None when it is malformed.

    pycocotools decodes a truncated string into uninitialised memory without complaint, so the
    string is parsed here, only to validate it: the same 5-bit LEB128-like code with deltas as
    pycocotools' ``rleFrString``, vectorised (about 10 us per mask).

    Returns:
        The run lengths, shape (N,), int64, or None.
    """
    c = np.frombuffer(counts, np.uint8).astype(np.int64) - 48
    if c.size == 0:
        return np.zeros(0, np.int64)
    if c.min() < 0 or c.max() > 63:
        return None
    end = (c & 0x20) == 0  # last character of each number
    if not end[-1]:
        return None
    starts = np.concatenate([[0], np.flatnonzero(end[:-1]) + 1])
    group = np.cumsum(np.concatenate([[0], end[:-1].astype(np.int64)]))
    k = np.arange(c.size) - starts[group]  # position inside the number
    if k.max() > 11:  # more than 60 bits: not a run length
        return None
    x = np.add.reduceat((c & 0x1F) << (5 * k), starts)
    last = np.flatnonzero(end)
    negative = (c[last] & 0x10) != 0
    x[negative] -= np.left_shift(1, 5 * (k[last][negative] + 1))
    out = x.copy()
    out[1::2] = np.cumsum(x[1::2])
    if out.size > 2:
        out[2::2] = np.cumsum(x[2::2])
    return out


def check_rle(seg: Mapping, hw: tuple[int, int] | None, where: str,
               full: bool = True) -> tuple[dict | None, tuple[int, int]]:
    """Check an RLE dict (``full``: its run lengths too) and return it ready for pycocotools."""
    size = seg.get("size")
    if (not isinstance(size, (list, tuple)) or len(size) != 2
            or not all(isinstance(s, (int, np.integer)) and s > 0 for s in size)):
        raise MaskError(f"{where}: malformed RLE, 'size' must be [height, width], got {size!r}")
    rle_hw = (int(size[0]), int(size[1]))
    if hw is not None and rle_hw != hw:
        raise MaskError(f"{where}: mask size {rle_hw[0]}x{rle_hw[1]} (HxW) does not match its image "
                        f"{hw[0]}x{hw[1]}")
    counts = seg.get("counts")
    total = rle_hw[0] * rle_hw[1]
    if not full:
        if not isinstance(counts, (str, bytes, list)):
            raise MaskError(f"{where}: malformed RLE, 'counts' must be a str, bytes or a list of "
                            f"ints, got {type(counts).__name__}")
        return None, rle_hw
    if isinstance(counts, (str, bytes)):
        raw = counts.encode("ascii", "replace") if isinstance(counts, str) else counts
        runs = _counts_from_string(raw)
        if runs is None or (runs.size and runs.min() < 0) or int(runs.sum()) != total:
            raise MaskError(f"{where}: malformed RLE, compressed 'counts' do not describe "
                            f"{rle_hw[0]}x{rle_hw[1]} pixels")
        return {"size": list(rle_hw), "counts": raw}, rle_hw
    if isinstance(counts, list):
        if (not all(isinstance(c, (int, np.integer)) and c >= 0 for c in counts)
                or sum(counts) != total):
            raise MaskError(f"{where}: malformed RLE, uncompressed 'counts' must be non-negative "
                            f"ints summing to {total} (H*W)")
        return mask_utils.frPyObjects({"size": list(rle_hw), "counts": list(counts)}, *rle_hw), rle_hw
    raise MaskError(f"{where}: malformed RLE, 'counts' must be a str, bytes or a list of ints, "
                    f"got {type(counts).__name__}")


def to_rle(seg: Any, hw: tuple[int, int] | None, where: str) -> dict:
    """Validate a COCO segmentation and return it as one compressed RLE (bytes counts)."""
    if isinstance(seg, Mapping):
        return check_rle(seg, hw, where)[0]
    if isinstance(seg, list):
        if hw is None:
            raise MaskError(f"{where}: a polygon needs the image's 'height' and 'width'")
        polys = []
        for poly in seg:
            if (not isinstance(poly, (list, tuple)) or len(poly) < 6 or len(poly) % 2
                    or not all(isinstance(v, (int, float)) for v in poly)):
                raise MaskError(f"{where}: malformed polygon, each must be a flat list of at "
                                f"least 3 (x, y) numbers")
            polys.append([float(v) for v in poly])
        if not polys:
            raise MaskError(f"{where}: empty polygon list")
        return mask_utils.merge(mask_utils.frPyObjects(polys, hw[0], hw[1]))
    raise MaskError(f"{where}: 'segmentation' must be an RLE dict or a list of polygons, "
                    f"got {type(seg).__name__}")


def decode_segmentation(seg: Any, image_hw: tuple[int, int] | None = None) -> np.ndarray:
    """Decode one COCO segmentation (RLE of any kind, or polygons) to a boolean mask.

    Args:
        seg: compressed/uncompressed RLE dict or a list of polygons.
        image_hw: (height, width) of the image; required for polygons, checked against RLE.

    Returns:
        Mask of shape (H, W), bool (C-ordered).

    Raises:
        MaskError: malformed segmentation or a size that does not match ``image_hw``.
    """
    hw = None if image_hw is None else (int(image_hw[0]), int(image_hw[1]))
    rle = to_rle(seg, hw, "segmentation")
    return np.ascontiguousarray(mask_utils.decode(rle).astype(bool))
