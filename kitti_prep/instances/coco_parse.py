"""Reading a COCO JSON of instance masks: the file, its images and categories, each annotation's
image and the rules of what is kept (classes, score), every check naming the file and the entry.

Accepted inputs are the two of :mod:`kitti_prep.instances.coco` (a dataset dict, or a
detection-results list with its images). The file is streamed
(:mod:`kitti_prep.instances.json_stream`); :class:`kitti_prep.instances.coco.MaskIndex` builds its
index from what this module reads, and the segmentations themselves are decoded by
:mod:`kitti_prep.instances.segmentation`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
import json
import os
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from kitti_prep.errors import MaskError


COCO_NAMES = {
    1: "person", 2: "bicycle", 3: "car", 4: "motorcycle", 5: "airplane", 6: "bus", 7: "train",
    8: "truck", 9: "boat", 10: "traffic light", 11: "fire hydrant", 13: "stop sign",
    14: "parking meter", 15: "bench", 16: "bird", 17: "cat", 18: "dog", 19: "horse", 20: "sheep",
    21: "cow", 22: "elephant", 23: "bear", 24: "zebra", 25: "giraffe", 27: "backpack",
    28: "umbrella", 31: "handbag", 32: "tie", 33: "suitcase", 34: "frisbee", 35: "skis",
    36: "snowboard", 37: "sports ball", 38: "kite", 39: "baseball bat", 40: "baseball glove",
    41: "skateboard", 42: "surfboard", 43: "tennis racket", 44: "bottle", 46: "wine glass",
    47: "cup", 48: "fork", 49: "knife", 50: "spoon", 51: "bowl", 52: "banana", 53: "apple",
    54: "sandwich", 55: "orange", 56: "broccoli", 57: "carrot", 58: "hot dog", 59: "pizza",
    60: "donut", 61: "cake", 62: "chair", 63: "couch", 64: "potted plant", 65: "bed",
    67: "dining table", 70: "toilet", 72: "tv", 73: "laptop", 74: "mouse", 75: "remote",
    76: "keyboard", 77: "cell phone", 78: "microwave", 79: "oven", 80: "toaster", 81: "sink",
    82: "refrigerator", 84: "book", 85: "clock", 86: "vase", 87: "scissors", 88: "teddy bear",
    89: "hair drier", 90: "toothbrush"}
"""COCO 2017 category ids and names (what torchvision's and detectron2's COCO models output)."""


def _load_json(path: Path, what: str) -> Any:
    try:
        with open(path, encoding="utf-8-sig") as f:
            return json.load(f)
    except FileNotFoundError:
        raise MaskError(f"{what} {path} not found") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise MaskError(f"{what} {path} is not valid JSON: {exc}") from None


def _image_table(images: Any, src: str) -> dict[Any, dict]:
    """``image_id -> {"file_name", "height"?, "width"?}`` from a list or a mapping."""
    table: dict[Any, dict] = {}
    if isinstance(images, Mapping):
        items = []
        for key, val in images.items():
            if isinstance(val, str):
                items.append({"id": key, "file_name": val})
            elif isinstance(val, Mapping):
                items.append({"id": key, **val})
            else:
                raise MaskError(f"{src}: image {key!r} must map to a file name or an image dict")
    elif isinstance(images, list):
        items = images
    else:
        raise MaskError(f"{src}: 'images' must be a list of image dicts or a mapping")
    for i, img in enumerate(items):
        if not isinstance(img, Mapping) or "id" not in img or "file_name" not in img:
            raise MaskError(f"{src}: image #{i} lacks the field 'id' or 'file_name'")
        if isinstance(img["id"], bool) or not isinstance(img["id"], (int, str)):
            raise MaskError(f"{src}: image #{i} has id {img['id']!r}; an id must be an integer or a string")
        if not isinstance(img["file_name"], str):
            raise MaskError(f"{src}: image #{i} has file_name {img['file_name']!r}; it must be a string")
        if img["id"] in table or (isinstance(img["id"], int) and str(img["id"]) in table):
            other = table.get(img["id"]) or table[str(img["id"])]
            raise MaskError(f"{src}: images {other['file_name']} and {img['file_name']} share the "
                            f"id {img['id']!r}; every image needs its own id")
        table[img["id"]] = dict(img)
        # JSON object keys are strings: accept "17" for 17 and back.
        if isinstance(img["id"], str) and img["id"].isdigit():
            table.setdefault(int(img["id"]), table[img["id"]])
    return table


def norm_rel(path: str) -> str:
    return str(PurePosixPath(str(path).replace("\\", "/")))


def placeholder_mask(hw: tuple[int, int]) -> np.ndarray:
    """An all-False (H, W) bool mask that takes no memory (a broadcast view, read-only)."""
    return np.broadcast_to(np.False_, hw)


def coco_category_ids(categories: Any, src: str) -> dict[int, int]:
    """Map a detector's category ids to COCO ids by the ``categories`` names.

    Args:
        categories: the JSON's ``categories`` list (``[{"id": 2, "name": "car"}, ...]``).
        src: the file, for messages.

    Returns:
        ``{given id: COCO id}``: a COCO class name (case and ``_``/``-`` ignored) maps to its COCO
        id; a name that is only the id's digits keeps the id; any other name maps to 0 (not a
        COCO class, dropped by the ``class`` rule).

    Raises:
        MaskError: ``categories`` is not a list of objects with an integer ``id`` and a ``name``.
    """
    if not isinstance(categories, list):
        raise MaskError(f"{src}: 'categories' must be a list of {{'id', 'name'}} objects")
    by_name = {_name_key(name): cid for cid, name in COCO_NAMES.items()}
    out: dict[int, int] = {}
    for i, cat in enumerate(categories):
        if (not isinstance(cat, Mapping) or isinstance(cat.get("id"), bool)
                or not isinstance(cat.get("id"), int) or not isinstance(cat.get("name"), str)):
            raise MaskError(f"{src}: category #{i} must be an object with an integer 'id' and a "
                            "string 'name'")
        name = cat["name"].strip()
        out[cat["id"]] = cat["id"] if name == str(cat["id"]) else by_name.get(_name_key(name), 0)
    return out


def _name_key(name: str) -> str:
    return name.lower().replace("_", " ").replace("-", " ").strip()


def read_coco(path: Path, what: str):
    """Stream ``path``: ``(type, other top-level values, annotation iterator or None)``."""
    from kitti_prep.instances.json_stream import iter_coco

    try:
        stream = iter_coco(path)
        _, kind = next(stream)
    except FileNotFoundError:
        raise MaskError(f"{what} {path} not found") from None
    except IsADirectoryError:
        raise MaskError(f"{what} {path} is a folder, not a JSON file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise MaskError(f"{what} {path} is not valid JSON: {exc}") from None
    return kind, stream


def guarded_stream(stream, path: Path, what: str):
    """Re-raise the stream's decoding errors as MaskError."""
    try:
        yield from stream
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise MaskError(f"{what} {path} is not valid JSON: {exc}") from None


def keep_rule(classes: Iterable[int] | None, score_min: float | None,
               only: Iterable[str] | None) -> Callable[[int, float, str], bool]:
    """The filter of :class:`MaskIndex`: which annotations have their segmentation stored.

    Args:
        classes: COCO category ids kept, or None for all.
        score_min: lowest score kept, or None for all (NaN never passes a given minimum).
        only: file names relative to the split root whose annotations are kept, or None for all.

    Returns:
        ``kept(category_id, score, rel_path) -> bool``.
    """
    keep_classes = None if classes is None else {int(c) for c in classes}
    keep_only = None if only is None else {norm_rel(r) for r in only}

    def kept(cat: int, score: float, rel: str) -> bool:
        return ((keep_classes is None or cat in keep_classes)
                and (score_min is None or score >= score_min)
                and (keep_only is None or rel in keep_only))

    return kept


def image_header(kind: str, stream, path: Path, images: Any,
                  what: str) -> tuple[dict[Any, dict], Any]:
    """The images and categories of a masks JSON (pass 1 of :class:`MaskIndex`).

    Args:
        kind: the JSON's top-level type from :func:`read_coco`: ``"dict"`` or ``"list"``.
        stream: its stream from :func:`read_coco`; a dict's is read to the end, a list's is left
            untouched (its items are the annotations).
        path: the JSON, for messages.
        images: the images of a results list (see :class:`MaskIndex`); ignored for a dict.
        what: what the file is, for messages.

    Returns:
        ``(image table, categories)``: :func:`_image_table` and the ``categories`` list of the
        file (or of the ``images`` JSON), or None where there is none.

    Raises:
        MaskError: a dict without ``images`` or ``annotations``, a results list without
            ``images``, an ``images`` JSON without an ``images`` list, or any other top level.
    """
    src = str(path)
    if kind == "dict":
        top: dict[str, Any] = {}
        for key, value in guarded_stream(stream, path, what):  # pass 1: all but annotations
            if key != "annotation":
                top[key] = value
        if "images" not in top or "annotations" not in top:
            raise MaskError(f"{src}: a COCO dict needs 'images' and 'annotations'")
        if not isinstance(top["annotations"], list):
            raise MaskError(f"{src}: 'annotations' must be a list")
        return _image_table(top["images"], src), top.get("categories")
    if kind == "list":
        if images is None:
            raise MaskError(f"{src} is a detection-results list: pass the images (a COCO JSON "
                            f"with 'images', a list, or a mapping id -> file_name)")
        categories = None
        if isinstance(images, (str, os.PathLike)):
            img_data = _load_json(Path(images), "images JSON")
            if not isinstance(img_data, Mapping) or "images" not in img_data:
                raise MaskError(f"images JSON {images} has no 'images' list")
            categories = img_data.get("categories")
            images = img_data["images"]
        return _image_table(images, src), categories
    raise MaskError(f"{src}: expected a COCO dict or a list of detections")


def annotation_name(ann: Any, i: int) -> str:
    """``"annotation <id>"``, or ``"annotation #<i>"`` (its position) where it has no ``id``."""
    if isinstance(ann, Mapping):
        return f"annotation {ann.get('id', '#' + str(i))}"
    return f"annotation #{i}"


def annotation_image(ann: Any, ann_name: str, id_to_rel: Mapping[Any, str], src: str) -> str:
    """The image an annotation belongs to, checking the annotation's fields first.

    Args:
        ann: one item of the JSON's annotations.
        ann_name: :func:`annotation_name`, for messages.
        id_to_rel: image id -> file name relative to the split root.
        src: the JSON file, for messages.

    Returns:
        The image's file name relative to the split root (``"17"`` also finds image 17).

    Raises:
        MaskError: not an object, no ``image_id``, ``category_id`` or ``segmentation``, an
            ``image_id`` that is neither an integer nor a string, or an unknown image.
    """
    if not isinstance(ann, Mapping):
        raise MaskError(f"{src}: {ann_name} is not an object")
    for key in ("image_id", "category_id", "segmentation"):
        if key not in ann:
            raise MaskError(f"{src}: {ann_name} lacks the field '{key}'")
    image_id = ann["image_id"]
    if isinstance(image_id, bool) or not isinstance(image_id, (int, str)):
        raise MaskError(f"{src}: {ann_name} has image_id {image_id!r}; it must be an "
                        "integer or a string")
    rel = id_to_rel.get(image_id)
    if rel is None and isinstance(image_id, str) and image_id.isdigit():
        rel = id_to_rel.get(int(image_id))
    if rel is None:
        raise MaskError(f"{src}: {ann_name} refers to unknown image {image_id!r} (not in "
                        f"'images')")
    return rel


def check_images_exist(rels: Iterable[str], root: Path, src: str) -> None:
    """Check that every image of a masks JSON is a file under the split root.

    Raises:
        MaskError: naming how many are missing and the first five.
    """
    missing = sorted(rel for rel in rels if not (root / rel).is_file())
    if missing:
        shown = ", ".join(missing[:5]) + (f" and {len(missing) - 5} more" if len(missing) > 5 else "")
        raise MaskError(f"{src}: {len(missing)} image(s) not found under {root}: {shown} "
                        f"(file_name must be relative to the split root)")
