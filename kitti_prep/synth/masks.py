"""Mask R-CNN-like instance detections from exact object maps, with controllable noise.

For every visible object (car, bus, truck, person) the clean detection is its exact visible
mask with score 1. The noisy version (``level`` > 0, 1 is the default) imitates a COCO-trained
Mask R-CNN on KITTI:

* boundary noise: the mask is blurred, perturbed by a smooth random field and re-thresholded
  (a wobbly boundary a pixel or two off), sometimes dilated or eroded, sometimes shifted;
* missed detections, more likely for small and for occluded/truncated objects;
* spurious small detections (blobs on buildings or the road, mostly "car" or "person", low score);
* class confusions: car -> truck, truck -> car, bus -> truck;
* scores: high for large unoccluded objects, lower for small or occluded ones;
* the order of the detections of an image is shuffled (the detector's ids mean nothing).

:class:`MaskKnobs` makes the hard cases more frequent (seeded like the rest): boundary noise of a
chosen width, detections missing regardless of size, more and larger spurious detections, more
class swaps. Its defaults reproduce the model above draw for draw (byte-identical output).

Every detection records which ground-truth object it came from (-1 for spurious ones), so
precision and recall of anything built on the masks can be scored.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import pycocotools.mask as mask_utils
from scipy.ndimage import find_objects, gaussian_filter

CATEGORIES = [
    {"id": 1, "name": "person", "supercategory": "person"},
    {"id": 3, "name": "car", "supercategory": "vehicle"},
    {"id": 6, "name": "bus", "supercategory": "vehicle"},
    {"id": 8, "name": "truck", "supercategory": "vehicle"},
]
FULL_AREA = 375 * 1242


@dataclass(frozen=True)
class MaskKnobs:
    """Hard-case knobs of :func:`noisy_detections` (the defaults change nothing).

    Attributes:
        boundary_px: (low, high) pixels: when set, every noisy mask is dilated or eroded (even
            odds) by a width drawn uniformly in this range, instead of the default's occasional
            1-2 px.
        drop: extra probability that a detection is missing from an image, whatever its size.
        spurious: mean number of spurious detections per image at noise level 1.
        spurious_area: (low, high) area of a spurious detection, pixels at 375 x 1242.
        spurious_score: (low, high) score of a spurious detection.
        confusion: factor on the class-swap probabilities (car/truck, bus -> truck).
        shuffle: shuffle the detections of an image (False keeps the object order).
    """

    boundary_px: tuple[int, int] | None = None
    drop: float = 0.0
    spurious: float = 0.5
    spurious_area: tuple[float, float] = (120.0, 1500.0)
    spurious_score: tuple[float, float] = (0.05, 0.6)
    confusion: float = 1.0
    shuffle: bool = True


@dataclass
class Detection:
    """One detection: boolean mask (H, W), COCO class, score, and the GT object (-1: spurious)."""

    mask: np.ndarray
    category_id: int
    score: float
    object_id: int
    true_category: int


def clean_detections(object_ids: np.ndarray, categories: dict[int, int], min_area: int = 1) -> list[Detection]:
    """Exact detections: one per object with at least ``min_area`` visible pixels, by object id.

    Args:
        object_ids: object id per pixel, (H, W) int; 0 = background.
        categories: object id -> COCO class.
    """
    out = []
    slices = find_objects(np.asarray(object_ids, dtype=np.int64))
    for k, sl in enumerate(slices):
        i = k + 1
        if sl is None or categories.get(i) not in (1, 3, 6, 8):
            continue
        crop = object_ids[sl] == i
        if crop.sum() < min_area:
            continue
        mask = np.zeros(object_ids.shape, bool)
        mask[sl] = crop
        out.append(Detection(mask, categories[i], 1.0, i, categories[i]))
    return out


def _bbox(mask: np.ndarray):
    rows = np.flatnonzero(mask.any(1))
    cols = np.flatnonzero(mask.any(0))
    return rows[0], rows[-1] + 1, cols[0], cols[-1] + 1


def noisy_detections(clean: list[Detection], full_area: dict[int, float], level: float,
                     rng: np.random.Generator, knobs: MaskKnobs | None = None) -> list[Detection]:
    """Mask R-CNN-like detections from clean ones.

    Args:
        clean: the clean detections of one image.
        full_area: object id -> area (pixels) of the object's unoccluded, untruncated outline
            (to judge occlusion).
        level: noise level (0 = return the clean detections in shuffled order).
        rng: random source (one per image for determinism).
        knobs: hard-case knobs (None: :class:`MaskKnobs` defaults).
    """
    knobs = knobs or MaskKnobs()
    if level <= 0:
        out = list(clean)
        return [out[i] for i in rng.permutation(len(out))] if knobs.shuffle else out
    h, w = clean[0].mask.shape if clean else (0, 0)
    area_scale = (h * w) / FULL_AREA if clean else 1.0
    out: list[Detection] = []
    for det in clean:
        area = float(det.mask.sum())
        small = np.exp(-area / (250.0 * area_scale))
        occl = float(np.clip(1.0 - area / max(full_area.get(det.object_id, area), 1.0), 0.0, 1.0))
        base = 0.03 if det.true_category != 1 else 0.08
        p_miss = min(0.95, level * (base + 0.6 * small + 0.4 * occl ** 2))
        if rng.uniform() < p_miss:
            continue
        if knobs.drop > 0 and rng.uniform() < knobs.drop:
            continue
        mask = _perturb(det.mask, level, rng, knobs.boundary_px)
        if not mask.any():
            continue
        cat = det.true_category
        u = rng.uniform()
        c = knobs.confusion * level
        if cat == 3 and u < 0.03 * c:
            cat = 8
        elif cat == 8 and u < 0.15 * c:
            cat = 3
        elif cat == 6 and u < 0.1 * c:
            cat = 8
        score = 0.995 - 0.5 * small - 0.3 * occl - abs(rng.normal(0, 0.04 * level))
        if cat != det.true_category:
            score -= 0.25
        score = float(np.clip(score, 0.06, 0.999))
        out.append(Detection(mask, cat, round(score, 4), det.object_id, det.true_category))
    for _ in range(int(rng.poisson(knobs.spurious * level))):
        out.append(_spurious(h, w, area_scale, rng, knobs) if h else None)
    out = [d for d in out if d is not None]
    return [out[i] for i in rng.permutation(len(out))] if knobs.shuffle else out


def _perturb(mask: np.ndarray, level: float, rng: np.random.Generator,
             boundary_px: tuple[int, int] | None = None) -> np.ndarray:
    v0, v1, u0, u1 = _bbox(mask)
    pad = 6
    h, w = mask.shape
    a0, a1, b0, b1 = max(v0 - pad, 0), min(v1 + pad, h), max(u0 - pad, 0), min(u1 + pad, w)
    crop = mask[a0:a1, b0:b1].astype(np.float32)
    size = float(np.sqrt(crop.sum()))  # object scale in pixels: small objects get gentler noise
    sigma = float(np.clip(0.1 * size, 0.4, 1.2 + 0.3 * level))
    field = gaussian_filter(rng.standard_normal(crop.shape).astype(np.float32), 2.0) * 4.0
    soft = cv2.GaussianBlur(crop, (0, 0), sigma)
    thr = 0.5 + min(0.18, 0.01 * size) * level * np.clip(field, -1.5, 1.5)
    out = soft > thr
    if not out.any():
        out = crop > 0
    if boundary_px is not None:
        k = int(rng.integers(boundary_px[0], boundary_px[1] + 1))
        kernel = np.ones((2 * k + 1, 2 * k + 1), np.uint8)
        grow = rng.uniform() < 0.5
        eroded = out if grow else cv2.erode(out.astype(np.uint8), kernel) > 0
        if grow:
            out = cv2.dilate(out.astype(np.uint8), kernel) > 0
        elif eroded.any():
            out = eroded
    else:
        r = rng.uniform() if size > 12 else 1.0  # no dilation/erosion of tiny masks
        k = int(rng.integers(1, 3))
        kernel = np.ones((2 * k + 1, 2 * k + 1), np.uint8)
        if r < 0.2 * level:
            out = cv2.dilate(out.astype(np.uint8), kernel) > 0
        elif r < 0.35 * level:
            out = cv2.erode(out.astype(np.uint8), kernel) > 0
    full = np.zeros_like(mask)
    full[a0:a1, b0:b1] = out
    if rng.uniform() < 0.3 * level:
        dy, dx = rng.integers(-1, 2, 2)
        full = np.roll(full, (int(dy), int(dx)), axis=(0, 1))
    return full


def _spurious(h: int, w: int, area_scale: float, rng: np.random.Generator,
              knobs: MaskKnobs) -> Detection:
    area = rng.uniform(*knobs.spurious_area) * area_scale
    aspect = rng.uniform(0.5, 2.0)
    ry = max(np.sqrt(area / (np.pi * aspect)), 1.5)
    rx = max(ry * aspect, 1.5)
    cy = rng.uniform(0.3 * h, 0.75 * h)
    cx = rng.uniform(0, w)
    yy, xx = np.ogrid[:h, :w]
    mask = ((yy - cy) / ry) ** 2 + ((xx - cx) / rx) ** 2 <= 1.0
    if not mask.any():
        mask[int(min(cy, h - 1)), int(min(cx, w - 1))] = True
    cat = 3 if rng.uniform() < 0.65 else (1 if rng.uniform() < 0.7 else 8)
    return Detection(mask, cat, round(float(rng.uniform(*knobs.spurious_score)), 4), -1, 0)


def encode(mask: np.ndarray) -> dict:
    """Compressed RLE of a mask with ``counts`` as str (JSON-ready)."""
    rle = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))
    return {"size": [int(rle["size"][0]), int(rle["size"][1])], "counts": rle["counts"].decode("ascii")}


def annotation(det: Detection, ann_id: int, image_id: int) -> dict:
    """A COCO annotation / result record of a detection (``bbox`` is ``toBbox`` of the RLE)."""
    rle = encode(det.mask)
    bbox = [float(x) for x in mask_utils.toBbox(rle)]
    return {"id": ann_id, "image_id": image_id, "category_id": int(det.category_id), "segmentation": rle,
            "score": float(det.score), "bbox": bbox, "area": int(det.mask.sum()), "iscrowd": 0}


@dataclass
class EncodedFrame:
    """One frame's detections as COCO records without ids (:func:`encode_frame`), what
    :meth:`MaskSet.add_frame` numbers and keeps.

    Attributes:
        file_names: the images of the frame (relative to the split root).
        clean: ``(annotation, gt_object_id)`` per exact detection.
        noisy: ``(annotation, identity)`` per noisy detection; identity: ``object_id``,
            ``category_id``, ``true_category``.
        sequence, frame: where the frame comes from.
    """

    file_names: list[str]
    clean: list[tuple[dict, int]]
    noisy: list[tuple[dict, dict]]
    sequence: str
    frame: int


def encode_frame(file_names: list[str], clean: list[Detection], noisy: list[Detection],
                 sequence: str, frame: int) -> EncodedFrame:
    """RLE-encode one frame's clean and noisy detections (see :class:`EncodedFrame`)."""
    return EncodedFrame(
        list(file_names), [(annotation(det, 0, 0), det.object_id) for det in clean],
        [(annotation(det, 0, 0), {"object_id": det.object_id, "category_id": det.category_id,
                                  "true_category": det.true_category}) for det in noisy],
        sequence, int(frame))


class MaskSet:
    """Collects the detections of a split's images and writes the three JSON files:
    ``masks.json`` (noisy), ``masks_clean.json`` (exact, with ``gt_object_id``) and the identity
    of each noisy detection (``synth_gt/<split>/detections.json``)."""

    def __init__(self, size: tuple[int, int], noise: float, seed: int):
        self.size, self.noise, self.seed = size, float(noise), int(seed)
        self.images: list[dict] = []
        self.noisy: list[dict] = []
        self.clean: list[dict] = []
        self.identity: list[dict] = []

    def add_frame(self, enc: EncodedFrame) -> None:
        """Add a frame that :func:`encode_frame` encoded (perhaps in another process): its
        images (copies of one frame, e.g. frame 10 in the scene flow and multiview archives)
        and their detections, numbered in the order of the calls."""
        for file_name in enc.file_names:
            image_id = len(self.images) + 1
            self.images.append({"id": image_id, "file_name": file_name, "height": self.size[0],
                                "width": self.size[1]})
            for ann, object_id in enc.clean:
                self.clean.append({**ann, "id": len(self.clean) + 1, "image_id": image_id,
                                   "gt_object_id": object_id})
            for ann, who in enc.noisy:
                self.noisy.append({**ann, "id": len(self.noisy) + 1, "image_id": image_id})
                self.identity.append({"id": len(self.noisy), "image_id": image_id, "file_name": file_name,
                                      "sequence": enc.sequence, "frame": enc.frame, **who})

    def write(self, out, gt_dir) -> None:
        """Write the JSON files under the split root ``out`` and the GT folder ``gt_dir``."""
        from kitti_prep.synth.gt_store import write_json

        info = {"description": f"kitti-prep synthetic Mask R-CNN-like detections, noise {self.noise}",
                "seed": self.seed}
        write_json(out / "masks.json", {"info": info, "images": self.images, "annotations": self.noisy,
                                        "categories": CATEGORIES})
        info = {"description": "kitti-prep synthetic exact instance masks", "seed": self.seed}
        write_json(out / "masks_clean.json", {"info": info, "images": self.images, "annotations": self.clean,
                                              "categories": CATEGORIES})
        write_json(gt_dir / "detections.json", {"masks": "masks.json", "noise": self.noise,
                                                "detections": self.identity})
