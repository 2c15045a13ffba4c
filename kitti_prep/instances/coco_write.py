"""Writing instance masks as a COCO dataset JSON (what :class:`kitti_prep.instances.coco.MaskIndex`
and pycocotools read), and the COCO category names of its classes.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
import json
import os
from pathlib import Path

import numpy as np
import pycocotools.mask as mask_utils

from kitti_prep.errors import MaskError
from kitti_prep.instances.coco_parse import COCO_NAMES, norm_rel
from kitti_prep.instances.segmentation import encode_mask, to_rle


def write_coco(path: str | os.PathLike, images: Iterable[Mapping],
               detections: Iterable[Mapping]) -> None:
    """Write masks as a COCO dataset JSON (atomic: a temporary file renamed into place).

    The file holds ``images``, ``annotations`` (one per detection, with ``id`` 1.., compressed RLE
    ``segmentation`` with str counts, ``area`` and ``bbox`` [x, y, w, h] from the mask,
    ``iscrowd`` 0, ``score``) and ``categories`` (the ids used). pycocotools' ``COCO(path)`` loads
    it, its ``annotations`` list is a valid results list for ``loadRes``, and :class:`MaskIndex`
    reads it back.

    Args:
        path: output file.
        images: dicts with ``id``, ``file_name`` (relative to the split root), ``height``, ``width``.
        detections: dicts with ``image_id``, ``category_id`` (COCO id), ``score`` and either
            ``mask`` (H, W) bool/uint8 or ``segmentation`` (an RLE dict).

    Raises:
        MaskError: a detection of an unknown image, a missing field, or a mask whose size does
            not match its image.
    """
    imgs = [{"id": int(im["id"]), "file_name": norm_rel(im["file_name"]),
             "height": int(im["height"]), "width": int(im["width"])} for im in images]
    by_id = {im["id"]: im for im in imgs}
    anns = []
    for i, det in enumerate(detections):
        where = f"{path}: detection #{i}"
        for key in ("image_id", "category_id", "score"):
            if key not in det:
                raise MaskError(f"{where} lacks the field '{key}'")
        img = by_id.get(int(det["image_id"]))
        if img is None:
            raise MaskError(f"{where} refers to unknown image {det['image_id']!r}")
        hw = (img["height"], img["width"])
        if "mask" in det:
            mask = np.asarray(det["mask"])
            if mask.shape != hw:
                raise MaskError(f"{where} of image {img['file_name']}: mask shape {mask.shape} does "
                                f"not match the image {hw[0]}x{hw[1]}")
            rle = encode_mask(mask)
        elif "segmentation" in det:
            raw = to_rle(det["segmentation"], hw, f"{where} of image {img['file_name']}")
            counts = raw["counts"]
            rle = {"size": list(raw["size"]),
                   "counts": counts.decode("ascii") if isinstance(counts, bytes) else counts}
        else:
            raise MaskError(f"{where} lacks the field 'mask' or 'segmentation'")
        enc = {"size": rle["size"], "counts": rle["counts"].encode("ascii")}
        anns.append({
            "id": len(anns) + 1,
            "image_id": img["id"],
            "category_id": int(det["category_id"]),
            "segmentation": rle,
            "area": float(mask_utils.area(enc)),
            "bbox": [float(v) for v in mask_utils.toBbox(enc)],
            "iscrowd": 0,
            "score": float(det["score"]),
        })
    cats = sorted({a["category_id"] for a in anns})
    data = {"images": imgs, "annotations": anns,
            "categories": [{"id": c, "name": COCO_NAMES.get(c, str(c))} for c in cats]}
    from kitti_prep.io._text import atomic_temporary

    path = Path(path)
    fd, tmp = atomic_temporary(path)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(data, f)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise

