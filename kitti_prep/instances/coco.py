"""Instance masks in COCO format, indexed by image: any Mask R-CNN's output, via pycocotools.

Accepted inputs (docs/kitti_formats.md §6):

* a COCO dataset dict ``{"images": [...], "annotations": [...]}`` (what :func:`write_coco`
  writes; ground-truth style annotations without ``score`` count as score 1.0);
* a detection-results list ``[{"image_id", "category_id", "segmentation", "score"}, ...]`` (what
  detectron2, mmdetection and pycocotools' ``loadRes`` use), together with the images, given as
  a list of image dicts, a mapping ``image_id -> file_name`` or ``image_id -> image dict``, or the
  path of a COCO JSON that holds ``images``.

Segmentations may be compressed RLE (``counts`` str or bytes), uncompressed RLE (``counts`` a
list of ints) or polygons (a list of flat ``[x0, y0, x1, y1, ...]`` lists). Image ``file_name``
is relative to the split root (the :attr:`kitti_prep.sample.FrameSpec.rel_path` of the frame).

This module is the index (:class:`MaskIndex`: masks by image path) and the check of a whole
file against a split (:func:`check_masks_file`). Reading the file is
:mod:`kitti_prep.instances.coco_parse`, the segmentation encodings
:mod:`kitti_prep.instances.segmentation`, and writing :mod:`kitti_prep.instances.coco_write`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
import os
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
import pycocotools.mask as mask_utils

from kitti_prep.errors import MaskError
from kitti_prep.instances.coco_parse import (annotation_image, annotation_name, check_images_exist,
                                             coco_category_ids, guarded_stream, image_header,
                                             keep_rule, norm_rel, placeholder_mask, read_coco)
from kitti_prep.instances.segmentation import check_rle, to_rle
from kitti_prep.sample import InstanceMask


__all__ = ["MaskIndex", "check_masks_file"]


class MaskIndex:
    """Instance masks of a split, from one COCO JSON, looked up by image path.

    The file is streamed (:mod:`kitti_prep.instances.json_stream`): memory holds the images, the
    per-annotation class and score, and the segmentations of the annotations kept; those that
    ``classes``/``score_min`` drop are never stored or decoded (:meth:`masks_for` gives them an
    all-False placeholder that costs no memory, so the alignment still counts them).

    Args:
        json_path: COCO dataset JSON or a detection-results list (see the module doc).
        split_root: when given, every image's ``file_name`` must exist under it; an absolute
            ``file_name`` under the root counts as relative to it (one outside is an error).
        images: the images for a results list (list of image dicts, mapping id -> file name or
            image dict, or the path of a COCO JSON with ``images`` and maybe ``categories``);
            ignored for a dataset dict.
        validate: also parse every kept RLE's run lengths and every polygon now (about 35 us
            per mask); by default that happens in :meth:`masks_for`, for the images a task
            uses, while fields, image ids, RLE sizes and types are always checked here.
        classes: COCO category ids kept (None: all); the others are not stored.
        score_min: lowest score kept (None: all; NaN never passes).
        only: file names (relative to the root) whose segmentations are stored; the other
            images' annotations are checked and counted but not kept (a build task's images).

    Category ids are mapped to COCO ids by the names of a ``categories`` list where the file
    (or the ``images`` JSON) has one (:func:`coco_category_ids`).

    Raises:
        MaskError: unreadable JSON; missing field (``image_id``, ``category_id``,
            ``segmentation``); two images with one ``id``; an annotation of an unknown image; an
            RLE whose size does not match its image's ``height``/``width``; a malformed RLE or
            polygon (with ``validate``, else from :meth:`masks_for`); images that do not exist
            under ``split_root``. Messages name the JSON file, the image and the annotation.
    """

    def __init__(self, json_path: str | os.PathLike, split_root: str | os.PathLike | None = None,
                 *, images: Any = None, validate: bool = False,
                 classes: Iterable[int] | None = None, score_min: float | None = None,
                 only: Iterable[str] | None = None):
        self.path = Path(json_path)
        src = str(self.path)
        self._root = Path(split_root) if split_root is not None else None
        kept = keep_rule(classes, score_min, only)
        what = "masks JSON"
        kind, stream = read_coco(self.path, what)
        table, categories = image_header(kind, stream, self.path, images, what)
        self.category_map = coco_category_ids(categories, src) if categories is not None else {}

        self._hw: dict[str, tuple[int, int] | None] = {}
        self._anns: dict[str, list[tuple[Any, int, float, str]]] = {}
        self._ids: dict[str, list[Any]] = {}
        id_to_rel = self._add_images(table, src)
        if kind == "dict":
            kind, stream = read_coco(self.path, what)  # pass 2: the annotations
        anns = (value for key, value in guarded_stream(stream, self.path, what)
                if key == "annotation")
        for i, ann in enumerate(anns):
            self._add_annotation(ann, i, id_to_rel, src, kept, validate)

        if split_root is not None:
            check_images_exist(self._anns, Path(split_root), src)

    def _add_images(self, table: Mapping[Any, dict], src: str) -> dict[Any, str]:
        """Register every image of the table with its size and no annotation yet.

        Args:
            table: :func:`_image_table`, image id -> image dict.
            src: the JSON file, for messages.

        Returns:
            Image id -> file name relative to the split root.

        Raises:
            MaskError: a ``height``/``width`` that is not an integer, or a ``file_name`` outside
                the split root.
        """
        id_to_rel: dict[Any, str] = {}
        for img in table.values():
            rel = self._relative(img["file_name"], src)
            id_to_rel[img["id"]] = rel
            h, w = img.get("height"), img.get("width")
            try:
                self._hw[rel] = (int(h), int(w)) if h is not None and w is not None else None
            except (TypeError, ValueError, OverflowError):
                raise MaskError(f"{src}: image {rel} has height {h!r} and width {w!r}; both must be "
                                "integers") from None
            self._anns.setdefault(rel, [])
            self._ids.setdefault(rel, [])
        return id_to_rel

    def _add_annotation(self, ann: Any, i: int, id_to_rel: Mapping[Any, str], src: str,
                        kept: Callable[[int, float, str], bool], validate: bool) -> None:
        """Check one annotation and add it to its image (its segmentation only if ``kept``).

        Args:
            ann: the ``i``-th item of the JSON's annotations.
            i: its position, the ``id`` of an annotation without one.
            id_to_rel: :meth:`_add_images`.
            src: the JSON file, for messages.
            kept: :func:`keep_rule`.
            validate: parse a kept segmentation's run lengths or polygons now.

        Raises:
            MaskError: as :class:`MaskIndex`.
        """
        ann_name = annotation_name(ann, i)
        rel = annotation_image(ann, ann_name, id_to_rel, src)
        where = f"{src}: {ann_name} of image {rel}"
        try:
            cat, score = int(ann["category_id"]), float(ann.get("score", 1.0))
        except (TypeError, ValueError, OverflowError):
            raise MaskError(f"{where}: 'category_id' and 'score' must be numbers") from None
        cat = self.category_map.get(cat, cat) if self.category_map else cat
        keep = kept(cat, score, rel)
        seg = ann["segmentation"]
        self._check_segmentation(seg, rel, where, full=validate and keep)
        self._anns[rel].append((seg if keep else None, cat, score, where))
        self._ids[rel].append(ann.get("id", i))

    def _check_segmentation(self, seg: Any, rel: str, where: str, full: bool) -> None:
        """Check a segmentation's type and RLE size; an RLE gives an image without one its size.

        Args:
            seg: the annotation's ``segmentation``.
            rel: its image, relative to the split root.
            where: the annotation, for messages.
            full: also parse the RLE's run lengths, or the polygons where the image's
                (height, width) is known.

        Raises:
            MaskError: neither an RLE dict nor a list, a malformed or wrongly sized RLE, or (with
                ``full``) malformed run lengths or polygons.
        """
        if isinstance(seg, Mapping):
            _, rle_hw = check_rle(seg, self._hw[rel], where, full=full)
            if self._hw[rel] is None:
                self._hw[rel] = rle_hw
        elif not isinstance(seg, list):
            to_rle(seg, None, where)  # raises the type error
        elif full and self._hw[rel] is not None:
            to_rle(seg, self._hw[rel], where)

    def _relative(self, file_name: str, src: str) -> str:
        """``file_name`` relative to the split root: an absolute one, or one that climbs out
        with ``..`` (``../root/<name>``), must lie under the root once resolved."""
        rel = norm_rel(file_name)
        pure = PurePosixPath(rel)
        if self._root is None or not (pure.is_absolute() or ".." in pure.parts):
            return rel
        full = Path(rel) if pure.is_absolute() else self._root / rel
        try:
            return full.resolve().relative_to(self._root.resolve()).as_posix()
        except ValueError:
            raise MaskError(f"{src}: image file_name {file_name} is not under the split root "
                            f"{self._root}; give file names relative to the root") from None

    def __contains__(self, rel_path: str) -> bool:
        return norm_rel(rel_path) in self._anns

    def __len__(self) -> int:
        return len(self._anns)

    @property
    def images(self) -> list[str]:
        """File names (relative to the split root) of every image in the JSON, sorted."""
        return sorted(self._anns)

    def dead_rules(self, classes: Iterable[int], score_min: float) -> list[str]:
        """One line for each alignment rule that drops every instance of the file.

        Args:
            classes: the COCO category ids kept (after the mapping by category names).
            score_min: the minimum score kept; NaN scores never pass.

        Returns:
            Zero, one or two lines (the ``class`` rule, then the ``score`` rule on the
            instances the class rule keeps).
        """
        keep = set(int(c) for c in classes)
        cats = [cat for anns in self._anns.values() for _, cat, _, _ in anns]
        if not cats:
            return []
        kept = [score for anns in self._anns.values() for _, cat, score, _ in anns if cat in keep]
        if not kept:
            found = ", ".join(str(c) for c in sorted(set(cats))[:10])
            return [f"masks file {self.path}: the 'class' rule drops all {len(cats)} instance(s): "
                    f"their category ids are {found}, the rigid classes kept are "
                    f"{', '.join(str(c) for c in sorted(keep))} (COCO ids; give 'categories' "
                    "with names to map another detector's ids)"]
        if not any(score >= score_min for score in kept):
            finite = [s for s in kept if np.isfinite(s)]
            top = f"the highest is {max(finite):.3g}" if finite else "all are NaN"
            return [f"masks file {self.path}: the 'score' rule drops all {len(kept)} instance(s) "
                    f"of the kept classes: no score reaches score_min {score_min} ({top})"]
        return []

    def annotation_ids(self, rel_path: str) -> list[Any]:
        """The annotation ``id`` of each instance :meth:`masks_for` returns, in the same order
        (for a results list without ids: the record's position in the list).

        Raises:
            MaskError: the image is not in the JSON.
        """
        rel = norm_rel(rel_path)
        if rel not in self._ids:
            raise MaskError(f"{self.path}: no entry for image {rel}")
        return list(self._ids[rel])

    def masks_for(self, rel_path: str, image_hw: tuple[int, int]) -> list[InstanceMask]:
        """Decode the instances of one image.

        Args:
            rel_path: the image's path relative to the split root (``FrameSpec.rel_path``).
            image_hw: (height, width) of the decoded image.

        Returns:
            One :class:`InstanceMask` per annotation, in file order; masks (H, W) bool. An
            annotation the index's ``classes``/``score_min``/``only`` filter dropped has an
            all-False read-only placeholder mask. An image listed without annotations gives ``[]``.

        Raises:
            MaskError: the image is not in the JSON, its masks do not match ``image_hw``, or a
                segmentation is malformed.
        """
        rel = norm_rel(rel_path)
        if rel not in self._anns:
            raise MaskError(f"{self.path}: no entry for image {rel} (run 'kitti-prep segment' over "
                            f"this split or check that file_name is relative to the split root)")
        hw = (int(image_hw[0]), int(image_hw[1]))
        declared = self._hw[rel]
        if declared is not None and declared != hw:
            raise MaskError(f"{self.path}: image {rel} is {hw[0]}x{hw[1]} (HxW) but its masks are "
                            f"{declared[0]}x{declared[1]}")
        out = []
        for seg, cat, score, where in self._anns[rel]:
            if seg is None:  # dropped by the class or score filter: never decoded
                out.append(InstanceMask(mask=placeholder_mask(hw), category_id=cat, score=score))
                continue
            rle = to_rle(seg, hw, where)
            mask = np.ascontiguousarray(mask_utils.decode(rle).astype(bool))
            out.append(InstanceMask(mask=mask, category_id=cat, score=score))
        return out


def check_masks_file(json_path: str | os.PathLike, split_root: str | os.PathLike,
                     params: Mapping[str, Any] | None = None,
                     warn: Any = None) -> "MaskIndex":
    """Read and check a build's masks file before any task starts; warn about dead rules.

    Args:
        json_path: the COCO JSON given as ``--masks``.
        split_root: the split root its ``file_name``s refer to.
        params: the pipeline's ``instances`` stage parameters (``classes``, ``score_min``).
        warn: called with one line for each alignment rule that drops every instance of the
            file (the detector's classes are not the rigid ones, or no score reaches
            ``score_min``); None: no warnings.

    Returns:
        The :class:`MaskIndex` of the file (classes and scores only, no segmentation kept).

    Raises:
        MaskError: as :class:`MaskIndex`.
    """
    from kitti_prep.instances.params import AlignParams

    index = MaskIndex(json_path, split_root, only=())
    align = AlignParams.from_dict(params or {})
    for line in index.dead_rules(align.classes, align.score_min):
        if warn is not None:
            warn(line)
    return index
