"""COCO inputs as detectors write them: streamed reading, ids, category names, filters."""

from __future__ import annotations

import json

import numpy as np
import pytest

from kitti_prep.errors import MaskError
from kitti_prep.instances import json_stream
from kitti_prep.instances.coco import MaskIndex
from kitti_prep.instances.coco_parse import coco_category_ids
from kitti_prep.instances.segmentation import encode_mask


def _mask(hw=(6, 8), box=(1, 4, 2, 6)):
    m = np.zeros(hw, bool)
    m[box[0]:box[1], box[2]:box[3]] = True
    return m


def _dataset(tmp_path, anns, images=None, categories=None, name="m.json"):
    data = {"images": images or [{"id": 1, "file_name": "a.png", "height": 6, "width": 8}],
            "annotations": anns}
    if categories is not None:
        data["categories"] = categories
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return path


def _ann(i, cat=3, score=0.9, seg=None, image_id=1):
    return {"id": i, "image_id": image_id, "category_id": cat, "score": score,
            "segmentation": seg or encode_mask(_mask())}


def test_coco_stream_reads_across_tiny_chunks_like_json_load(tmp_path, monkeypatch):
    anns = [_ann(i, score=0.1 * i, seg=encode_mask(_mask(box=(0, i % 6 + 1, 0, 8))))
            for i in range(1, 9)]
    path = _dataset(tmp_path, anns, categories=[{"id": 3, "name": "car"}])
    whole = MaskIndex(path).masks_for("a.png", (6, 8))
    monkeypatch.setattr(json_stream, "_CHUNK", 5)
    items = list(json_stream.iter_coco(path))
    assert [v for k, v in items if k == "annotation"] == json.loads(path.read_text())["annotations"]
    small = MaskIndex(path).masks_for("a.png", (6, 8))
    assert [(m.category_id, m.score) for m in small] == [(m.category_id, m.score) for m in whole]
    for a, b in zip(small, whole):
        np.testing.assert_array_equal(a.mask, b.mask)


def test_coco_stream_truncated_file_is_a_mask_error(tmp_path):
    path = _dataset(tmp_path, [_ann(1), _ann(2)])
    path.write_text(path.read_text()[:-30])
    with pytest.raises(MaskError, match="is not valid JSON"):
        MaskIndex(path)


def test_coco_two_images_with_one_id_are_refused(tmp_path):
    images = [{"id": 1, "file_name": "a.png"}, {"id": 1, "file_name": "b.png"}]
    with pytest.raises(MaskError, match="images a.png and b.png share the id 1"):
        MaskIndex(_dataset(tmp_path, [_ann(1)], images=images))


def test_coco_categories_map_by_name():
    cats = [{"id": 2, "name": "car"}, {"id": 7, "name": "Truck"}, {"id": 1, "name": "tree"},
            {"id": 10, "name": "10"}]
    assert coco_category_ids(cats, "x") == {2: 3, 7: 8, 1: 0, 10: 10}
    with pytest.raises(MaskError, match="category #0 must be an object"):
        coco_category_ids([{"id": "2", "name": "car"}], "x")


def test_coco_another_detectors_ids_are_mapped_in_the_index(tmp_path):
    path = _dataset(tmp_path, [_ann(1, cat=2)], categories=[{"id": 2, "name": "car"}])
    (m,) = MaskIndex(path).masks_for("a.png", (6, 8))
    assert m.category_id == 3


def test_coco_filtered_annotations_are_never_decoded(tmp_path):
    broken = {"size": [6, 8], "counts": "!!!"}  # malformed: decoding it would raise
    path = _dataset(tmp_path, [_ann(1, cat=1, seg=broken), _ann(2, score=0.1, seg=broken),
                               _ann(3, score=float("nan"), seg=broken), _ann(4)])
    with pytest.raises(MaskError, match="malformed RLE"):
        MaskIndex(path).masks_for("a.png", (6, 8))
    masks = MaskIndex(path, classes=(3, 6, 8), score_min=0.5).masks_for("a.png", (6, 8))
    assert [m.category_id for m in masks] == [1, 3, 3, 3]
    assert all(m.mask.strides == (0, 0) and not m.mask.any() for m in masks[:3])
    np.testing.assert_array_equal(masks[3].mask, _mask())


def test_coco_only_keeps_the_segmentations_of_the_given_images(tmp_path):
    images = [{"id": 1, "file_name": "a.png", "height": 6, "width": 8},
              {"id": 2, "file_name": "b.png", "height": 6, "width": 8}]
    path = _dataset(tmp_path, [_ann(1), _ann(2, image_id=2)], images=images)
    index = MaskIndex(path, only={"b.png"})
    assert index.masks_for("a.png", (6, 8))[0].mask.strides == (0, 0)
    np.testing.assert_array_equal(index.masks_for("b.png", (6, 8))[0].mask, _mask())


def test_coco_stream_extra_text_or_a_folder_is_a_mask_error(tmp_path):
    (tmp_path / "x.json").write_text('{"images": [], "annotations": []} tail')
    with pytest.raises(MaskError, match="is not valid JSON: extra data"):
        MaskIndex(tmp_path / "x.json")
    with pytest.raises(MaskError, match="is a folder, not a JSON file"):
        MaskIndex(tmp_path)
