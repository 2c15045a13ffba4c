"""COCO JSON in/out: pycocotools test vector, RLE/polygon round trips, every bad-input branch."""

from __future__ import annotations

import json
import re

import numpy as np
import pycocotools.mask as mask_utils
import pytest
from pycocotools.coco import COCO

from kitti_prep.errors import MaskError
from kitti_prep.instances.coco import MaskIndex
from kitti_prep.instances.coco_write import write_coco
from kitti_prep.instances.segmentation import decode_segmentation, encode_mask


def _vector_mask() -> np.ndarray:
    m = np.zeros((6, 8), bool)
    m[1:4, 2:7] = True
    return m


def test_encode_mask_matches_pycocotools_test_vector():
    rle = encode_mask(_vector_mask())
    assert rle == {"size": [6, 8], "counts": "=3300000005"}
    enc = {"size": rle["size"], "counts": rle["counts"].encode()}
    assert int(mask_utils.area(enc)) == 15
    assert list(mask_utils.toBbox(enc)) == [2, 1, 5, 3]
    other = np.zeros((6, 8), np.uint8)
    other[2:5, 3:8] = 1
    iou = mask_utils.iou([enc], [mask_utils.encode(np.asfortranarray(other))], [0])
    assert iou[0, 0] == pytest.approx(8 / 22)


def test_decode_segmentation_compressed_str_bytes_and_uncompressed_agree():
    m = _vector_mask()
    assert np.array_equal(decode_segmentation({"size": [6, 8], "counts": "=3300000005"}), m)
    assert np.array_equal(decode_segmentation({"size": [6, 8], "counts": b"=3300000005"}), m)
    # uncompressed counts run column-major: 6 + 6 zeros, then per column 1 zero, 3 ones, 2 zeros
    counts = [13] + [3, 3] * 4 + [3, 8]
    assert np.array_equal(decode_segmentation({"size": [6, 8], "counts": counts}), m)


def test_decode_segmentation_polygon_rectangle():
    # pixel (u, v) is inside when its centre lies in the polygon: u 2..6, v 1..3
    poly = [[1.5, 0.5, 6.5, 0.5, 6.5, 3.5, 1.5, 3.5]]
    assert np.array_equal(decode_segmentation(poly, (6, 8)), _vector_mask())


def _write_dataset(tmp_path, rng, n_images=3, hw=(40, 64)):
    images, dets, truth = [], [], {}
    for i in range(n_images):
        rel = f"seq/image_02/data/{i:010d}.png"
        images.append({"id": i + 7, "file_name": rel, "height": hw[0], "width": hw[1]})
        truth[rel] = []
        for k in range(i + 1):
            mask = rng.random(hw) < 0.3
            cls, score = int(rng.choice([1, 3, 6, 8])), float(rng.random())
            dets.append({"image_id": i + 7, "category_id": cls, "score": score, "mask": mask})
            truth[rel].append((mask, cls, score))
    path = tmp_path / "masks.json"
    write_coco(path, images, dets)
    return path, truth


def test_write_coco_then_mask_index_round_trips_rle(tmp_path):
    path, truth = _write_dataset(tmp_path, np.random.default_rng(0))
    index = MaskIndex(path)
    assert index.images == sorted(truth)
    for rel, expected in truth.items():
        got = index.masks_for(rel, (40, 64))
        assert len(got) == len(expected)
        for g, (mask, cls, score) in zip(got, expected):
            assert g.mask.dtype == bool and g.mask.shape == (40, 64)
            assert np.array_equal(g.mask, mask)
            assert (g.category_id, g.score) == (cls, pytest.approx(score))


def test_write_coco_output_loads_in_pycocotools_with_str_counts(tmp_path):
    path, truth = _write_dataset(tmp_path, np.random.default_rng(1))
    data = json.loads(path.read_text())
    assert all(isinstance(a["segmentation"]["counts"], str) for a in data["annotations"])
    coco = COCO(str(path))
    res = coco.loadRes([{k: v for k, v in a.items() if k not in ("bbox", "id")}
                        for a in data["annotations"]])
    ann = coco.anns[1]
    assert res.anns[1]["area"] == ann["area"] == float(mask_utils.decode(ann["segmentation"]).sum())
    assert not list(tmp_path.glob(".masks.json.*"))  # no temporary left behind


def test_mask_index_reads_polygon_annotations(tmp_path):
    data = {"images": [{"id": 1, "file_name": "a.png", "height": 6, "width": 8}],
            "annotations": [{"id": 5, "image_id": 1, "category_id": 3, "iscrowd": 0,
                             "segmentation": [[1.5, 0.5, 6.5, 0.5, 6.5, 3.5, 1.5, 3.5]]}]}
    path = tmp_path / "gt.json"
    path.write_text(json.dumps(data))
    (m,) = MaskIndex(path).masks_for("a.png", (6, 8))
    assert np.array_equal(m.mask, _vector_mask())
    assert (m.category_id, m.score) == (3, 1.0)  # ground truth without score counts as 1.0
    # and the polygon survives a write/read round trip as RLE
    write_coco(tmp_path / "rt.json", data["images"],
               [{"image_id": 1, "category_id": 3, "score": 1.0, "segmentation":
                 mask_utils.frPyObjects(data["annotations"][0]["segmentation"], 6, 8)[0]}])
    (m2,) = MaskIndex(tmp_path / "rt.json").masks_for("a.png", (6, 8))
    assert np.array_equal(m2.mask, _vector_mask())


@pytest.mark.parametrize("form", ["list", "mapping_name", "mapping_dict", "path"])
def test_mask_index_results_list_with_images(tmp_path, form):
    rle = encode_mask(_vector_mask())
    results = [{"image_id": 17, "category_id": 8, "segmentation": rle, "score": 0.75,
                "bbox": [2, 1, 5, 3]}]
    (tmp_path / "res.json").write_text(json.dumps(results))
    image = {"id": 17, "file_name": "x/000017.png", "height": 6, "width": 8}
    images = {"list": [image], "mapping_name": {17: "x/000017.png"},
              "mapping_dict": {17: {"file_name": "x/000017.png"}}, "path": tmp_path / "gt.json"}[form]
    (tmp_path / "gt.json").write_text(json.dumps({"images": [image]}))
    index = MaskIndex(tmp_path / "res.json", images=images)
    (m,) = index.masks_for("x/000017.png", (6, 8))
    assert np.array_equal(m.mask, _vector_mask()) and (m.category_id, m.score) == (8, 0.75)
    assert index.annotation_ids("x/000017.png") == [0]  # no ids in a results list: positions


def test_mask_index_checks_images_exist_under_split_root(tmp_path):
    path, truth = _write_dataset(tmp_path, np.random.default_rng(2), n_images=2)
    root = tmp_path / "root"
    first = root / sorted(truth)[0]
    first.parent.mkdir(parents=True)
    first.write_bytes(b"")
    with pytest.raises(MaskError, match=r"1 image\(s\) not found under .*0000000001\.png"):
        MaskIndex(path, root)
    (root / sorted(truth)[1]).write_bytes(b"")
    assert len(MaskIndex(path, root)) == 2


def _one(tmp_path, ann: dict, image: dict | None = None):
    image = image or {"id": 1, "file_name": "img/000001.png", "height": 6, "width": 8}
    path = tmp_path / "bad.json"
    path.write_text(json.dumps({"images": [image], "annotations": [ann]}))
    return path


GOOD_RLE = {"size": [6, 8], "counts": "=3300000005"}


def test_mask_index_size_mismatch_names_file_image_and_annotation(tmp_path):
    path = _one(tmp_path, {"id": 42, "image_id": 1, "category_id": 3, "score": 0.9,
                           "segmentation": {"size": [375, 1242], "counts": "PQ"}})
    with pytest.raises(MaskError, match=r"bad\.json: annotation 42 of image img/000001\.png: "
                                        r"mask size 375x1242 .* does not match its image 6x8"):
        MaskIndex(path)


def test_mask_index_masks_for_checks_the_decoded_image_size(tmp_path):
    path = _one(tmp_path, {"id": 1, "image_id": 1, "category_id": 3, "segmentation": GOOD_RLE})
    with pytest.raises(MaskError, match=r"image img/000001\.png is 375x1242 .* masks are 6x8"):
        MaskIndex(path).masks_for("img/000001.png", (375, 1242))


def test_mask_index_rle_size_checked_in_masks_for_without_declared_size(tmp_path):
    path = _one(tmp_path, {"id": 3, "image_id": 1, "category_id": 3, "segmentation": GOOD_RLE},
                image={"id": 1, "file_name": "img/000001.png"})
    with pytest.raises(MaskError, match=r"is 5x8 \(HxW\) but its masks are 6x8"):
        MaskIndex(path).masks_for("img/000001.png", (5, 8))


def test_mask_index_unknown_image(tmp_path):
    path = _one(tmp_path, {"id": 9, "image_id": 2, "category_id": 3, "segmentation": GOOD_RLE})
    with pytest.raises(MaskError, match=r"bad\.json: annotation 9 refers to unknown image 2"):
        MaskIndex(path)


def test_mask_index_masks_for_an_image_not_in_the_json(tmp_path):
    path = _one(tmp_path, {"id": 1, "image_id": 1, "category_id": 3, "segmentation": GOOD_RLE})
    index = MaskIndex(path)
    assert "img/000002.png" not in index
    with pytest.raises(MaskError, match=r"no entry for image img/000002\.png"):
        index.masks_for("img/000002.png", (6, 8))
    with pytest.raises(MaskError, match=r"no entry for image img/000002\.png"):
        index.annotation_ids("img/000002.png")


@pytest.mark.parametrize("seg, message", [
    ({"size": [6, 8], "counts": "=33000000055555"}, "compressed 'counts' do not describe 6x8"),
    ({"size": [6, 8], "counts": ""}, "compressed 'counts' do not describe 6x8"),
    ({"size": [6, 8], "counts": "3"}, "compressed 'counts' do not describe 6x8"),
    ({"size": [6, 8], "counts": "=3\x7f"}, "compressed 'counts' do not describe 6x8"),
    ({"size": [6], "counts": "=3300000005"}, r"'size' must be \[height, width\]"),
    ({"counts": "=3300000005"}, r"'size' must be \[height, width\]"),
    ({"size": [6, 8], "counts": [100, 3]}, "uncompressed 'counts' must be non-negative ints summing to 48"),
    ({"size": [6, 8], "counts": [-1, 49]}, "uncompressed 'counts' must be non-negative"),
    ({"size": [6, 8], "counts": 17}, "'counts' must be a str, bytes or a list of ints, got int"),
    ({"size": [6, 8]}, "'counts' must be a str, bytes or a list of ints, got NoneType"),
])
def test_mask_index_malformed_rle(tmp_path, seg, message):
    path = _one(tmp_path, {"id": 4, "image_id": 1, "category_id": 3, "segmentation": seg})
    pattern = r"bad\.json: annotation 4 of image img/000001\.png: malformed RLE, " + message
    with pytest.raises(MaskError, match=pattern):
        MaskIndex(path, validate=True)
    try:  # by default the run lengths are checked when the image's masks are decoded
        index = MaskIndex(path)
    except MaskError as exc:  # sizes and types are always checked at once
        assert re.search(pattern, str(exc))
        return
    with pytest.raises(MaskError, match=pattern):
        index.masks_for("img/000001.png", (6, 8))


@pytest.mark.parametrize("seg, message", [
    ([[1, 2, 3, 4]], "malformed polygon"),
    ([[1, 2, 3, 4, 5, 6, 7]], "malformed polygon"),
    ([["a", 2, 3, 4, 5, 6]], "malformed polygon"),
    ([], "empty polygon list"),
    ("rle", "'segmentation' must be an RLE dict or a list of polygons, got str"),
])
def test_mask_index_malformed_polygon(tmp_path, seg, message):
    path = _one(tmp_path, {"id": 4, "image_id": 1, "category_id": 3, "segmentation": seg})
    with pytest.raises(MaskError, match=message):
        MaskIndex(path, validate=True)
    with pytest.raises(MaskError, match=message):
        MaskIndex(path).masks_for("img/000001.png", (6, 8))


def test_mask_index_polygon_needs_image_size(tmp_path):
    path = _one(tmp_path, {"id": 4, "image_id": 1, "category_id": 3,
                           "segmentation": [[1, 1, 5, 1, 5, 5]]},
                image={"id": 1, "file_name": "img/000001.png"})
    index = MaskIndex(path)
    (m,) = index.masks_for("img/000001.png", (6, 8))  # the decoded image gives the size
    assert m.mask.shape == (6, 8) and m.mask.any()


@pytest.mark.parametrize("field", ["image_id", "category_id", "segmentation"])
def test_mask_index_missing_field(tmp_path, field):
    ann = {"id": 11, "image_id": 1, "category_id": 3, "segmentation": GOOD_RLE}
    del ann[field]
    with pytest.raises(MaskError, match=rf"bad\.json: annotation 11 lacks the field '{field}'"):
        MaskIndex(_one(tmp_path, ann))


def test_mask_index_results_list_names_the_detection_number(tmp_path):
    (tmp_path / "res.json").write_text(json.dumps([
        {"image_id": 1, "category_id": 3, "segmentation": GOOD_RLE, "score": 0.5},
        {"image_id": 1, "category_id": 3, "score": 0.5}]))
    with pytest.raises(MaskError, match=r"annotation #1 lacks the field 'segmentation'"):
        MaskIndex(tmp_path / "res.json", images={1: "a.png"})


def test_mask_index_bad_numbers(tmp_path):
    path = _one(tmp_path, {"id": 4, "image_id": 1, "category_id": "car", "segmentation": GOOD_RLE})
    with pytest.raises(MaskError, match="'category_id' and 'score' must be numbers"):
        MaskIndex(path)


def test_mask_index_file_level_errors(tmp_path):
    with pytest.raises(MaskError, match=r"masks JSON .*nope\.json not found"):
        MaskIndex(tmp_path / "nope.json")
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(MaskError, match=r"broken\.json is not valid JSON"):
        MaskIndex(tmp_path / "broken.json")
    (tmp_path / "res.json").write_text("[]")
    with pytest.raises(MaskError, match="is a detection-results list: pass the images"):
        MaskIndex(tmp_path / "res.json")
    (tmp_path / "half.json").write_text('{"images": []}')
    with pytest.raises(MaskError, match="needs 'images' and 'annotations'"):
        MaskIndex(tmp_path / "half.json")
    (tmp_path / "num.json").write_text("3")
    with pytest.raises(MaskError, match="expected a COCO dict or a list of detections"):
        MaskIndex(tmp_path / "num.json")
    (tmp_path / "noname.json").write_text('{"images": [{"id": 1}], "annotations": []}')
    with pytest.raises(MaskError, match=r"image #0 lacks the field 'id' or 'file_name'"):
        MaskIndex(tmp_path / "noname.json")
    (tmp_path / "gt.json").write_text('{"annotations": []}')
    with pytest.raises(MaskError, match=r"images JSON .*gt\.json has no 'images' list"):
        MaskIndex(tmp_path / "res.json", images=tmp_path / "gt.json")


def test_mask_index_image_without_annotations_gives_empty_list(tmp_path):
    path = tmp_path / "m.json"
    write_coco(path, [{"id": 1, "file_name": "a.png", "height": 6, "width": 8}], [])
    assert MaskIndex(path).masks_for("a.png", (6, 8)) == []


def test_write_coco_rejects_bad_detections(tmp_path):
    images = [{"id": 1, "file_name": "a.png", "height": 6, "width": 8}]
    out = tmp_path / "o.json"
    with pytest.raises(MaskError, match="detection #0 refers to unknown image 2"):
        write_coco(out, images, [{"image_id": 2, "category_id": 3, "score": 1, "mask": _vector_mask()}])
    with pytest.raises(MaskError, match=r"detection #0 of image a\.png: mask shape \(5, 8\) does not match"):
        write_coco(out, images, [{"image_id": 1, "category_id": 3, "score": 1,
                                  "mask": np.zeros((5, 8), bool)}])
    with pytest.raises(MaskError, match="detection #0 lacks the field 'score'"):
        write_coco(out, images, [{"image_id": 1, "category_id": 3, "mask": _vector_mask()}])
    with pytest.raises(MaskError, match="lacks the field 'mask' or 'segmentation'"):
        write_coco(out, images, [{"image_id": 1, "category_id": 3, "score": 1}])
    with pytest.raises(MaskError, match=r"a mask must have shape \(H, W\)"):
        encode_mask(np.zeros((2, 2, 2)))
    assert not out.exists()
