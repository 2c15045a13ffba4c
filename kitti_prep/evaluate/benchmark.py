"""Whole-benchmark evaluations: predictions in, pixel-weighted devkit figures (and maps) out.

Library entry points behind ``kitti-prep evaluate``:

- :func:`evaluate_outliers` for ``disparity`` (D1, plus D2 where the prediction and GT allow),
  ``flow`` (Fl) and ``sceneflow`` (D1, D2, Fl, SF) on scene flow 2015 training;
- :func:`evaluate_depth` for the depth metrics on the same GT;
- :func:`evaluate_boxes` for the box-IoU table on KITTI tracking labels.

Predictions come from a ``preds.h5`` (:class:`~kitti_prep.evaluate.predictions.PredictionFile`)
or a KITTI result folder (``disp_0/``, ``disp_1/``, ``flow/``).
"""

from __future__ import annotations

import re
from contextlib import contextmanager
from functools import partial
from pathlib import Path

import numpy as np

from kitti_prep.errors import ConfigError, KittiPrepError, ShapeError
from kitti_prep.evaluate import scene_flow_gt as sfgt
from kitti_prep.evaluate.outliers import OutlierCounts, image_counts
from kitti_prep.evaluate.predictions import (
    PredictionFile,
    estimate_from_prediction,
    read_submission,
    resize_prediction,
    submission_scenes,
)

TASKS = {
    # task: (GT maps needed, estimates needed, metrics)
    "disparity": (("disp_occ_0", "obj_map"), ("disp_0",), ("D1",)),
    "flow": (("flow_occ", "obj_map"), ("flow",), ("Fl",)),
    "sceneflow": (("disp_occ_0", "disp_occ_1", "flow_occ", "obj_map"), ("disp_0", "disp_1", "flow"),
                  ("D1", "D2", "Fl", "SF")),
}
STRIP_IMAGES = 20
"""Error maps put into the strip (the devkit also draws the first 20 images)."""


def _fit(pred, pred_file, size):
    """The prediction at the GT's size: rows stored at the shard's size are resized, a native
    row of another size is an error."""
    if tuple(pred.size) == tuple(size):
        return pred
    if not pred.native:
        return resize_prediction(pred, size)
    raise ShapeError(f"prediction {pred.key} in {pred_file} has native size {pred.size[1]} x "
                     f"{pred.size[0]} px but the ground truth of scene "
                     f"{sfgt.scene_of_key(pred.key)} is {size[1]} x {size[0]} px")


def _load_h5(f: PredictionFile, i: int, est_names, size) -> dict:
    return estimate_from_prediction(_fit(f[i], f.path, size), est_names)


def _load_h5_depth(f: PredictionFile, i: int, size):
    pred = _fit(f[i], f.path, size)
    depth = estimate_from_prediction(pred, ("depth",))["depth"]
    return {"depth": depth}, (None if pred.K is None else float(pred.K[0, 0])), pred.baseline


@contextmanager
def _sources(pred_file, pred_dir, est_names, depth: bool = False):
    """``[(scene, load(size) -> estimates)]`` from exactly one prediction source; a preds.h5
    stays open while the list is used and each image is read only when loaded."""
    if (pred_file is None) == (pred_dir is None):
        raise ConfigError("give exactly one prediction source: --pred preds.h5 or --pred-dir DIR")
    if pred_file is not None:
        with PredictionFile(pred_file) as f:
            if "flow" in est_names or "disp_1" in est_names:
                f.require(("depth", "K", "baseline", "T_src_tgt"), "the flow / second-frame "
                          "disparity by view synthesis")
            yield [(sfgt.scene_of_key(key),
                    partial(_load_h5_depth, f, i) if depth else partial(_load_h5, f, i, est_names))
                   for i, key in enumerate(f.keys)]
        return
    scenes = submission_scenes(pred_dir, est_names[0])
    if depth:
        yield [(s, lambda size, s=s: (read_submission(pred_dir, s, est_names, size), None, None))
               for s in scenes]
    else:
        yield [(s, partial(read_submission, pred_dir, s, est_names)) for s in scenes]


def _gt_size(gt: dict) -> tuple[int, int]:
    for name in ("disp_occ_0", "flow_occ", "obj_map"):
        if name in gt:
            return tuple(np.shape(gt[name])[:2])
    raise ConfigError("no ground-truth map loaded")


def evaluate_outliers(task: str, root: str | Path, pred_file: str | Path | None = None,
                      pred_dir: str | Path | None = None, interpolate: bool = True,
                      maps_dir: str | Path | None = None, progress: bool = False,
                      gt: str = "occ") -> dict:
    """Devkit bad-pixel rates of a prediction on scene flow 2015 training.

    Args:
        task: ``"disparity"``, ``"flow"`` or ``"sceneflow"``.
        root: split root holding ``data_scene_flow/training`` (see :mod:`scene_flow_gt`).
        pred_file: a ``preds.h5`` (flow and D2 by view synthesis), or
        pred_dir: a KITTI result folder (``disp_0/``, ``disp_1/``, ``flow/``).
        interpolate: devkit background interpolation of missing estimates (default).
        maps_dir: write per-image error maps ``<maps_dir>/<metric>/<scene>_10.png`` and strips
            ``<maps_dir>/<metric>_strip.png`` (first 20 images) in the devkit's colours.
        progress: show a progress bar on stderr.
        gt: ``"occ"`` (all pixels with GT: the official table) or ``"noc"`` (non-occluded
            pixels only: ``disp_noc_0``, ``disp_noc_1``, ``flow_noc``), as the devkit reports both.

    Returns:
        ``{"task", "images", "interpolate", "gt", "metrics": {"D1": {...}, ...}, "per_image": [...]}``;
        rates in percent, pixel-weighted over all images (counts summed, divided at the end).

    Raises:
        ConfigError: unknown task or not exactly one prediction source.
        DataLayoutError / CorruptFileError / ShapeError: missing, badly encoded or wrongly sized
            files, each named.
    """
    if task not in TASKS:
        raise ConfigError(f"unknown evaluation {task!r}; choose from {', '.join(TASKS)}")
    if gt not in ("occ", "noc"):
        raise ConfigError(f"gt must be 'occ' or 'noc', got {gt!r}")
    gt_names, est_names, metric_names = TASKS[task]
    d2 = task == "disparity" and _d2_possible(root, pred_file, pred_dir, gt)
    if d2:
        gt_names = gt_names + ("disp_occ_1",)
        est_names, metric_names = ("disp_0", "disp_1"), ("D1", "D2")
    totals = {m: OutlierCounts() for m in metric_names}
    per_image, maps = [], {m: [] for m in metric_names}
    with _sources(pred_file, pred_dir, est_names) as items:
        if not items:
            raise ConfigError("the predictions hold no image to evaluate")
        files = tuple(n.replace("_occ", f"_{gt}") for n in gt_names)
        sfgt.preflight(root, [s for s, _ in items], files)
        for scene, load in _progress(items, progress, f"evaluate {task}"):
            maps_gt = sfgt.load_gt(root, scene, files)
            if gt == "noc":  # evaluate the noc maps under the names the counters use
                maps_gt = {k.replace("_noc", "_occ"): v for k, v in maps_gt.items()
                           if "_occ" not in k}
            est = load(_gt_size(maps_gt))
            counts, images = _image_counts(maps_gt, est, metric_names, interpolate,
                                           maps_dir is not None)
            row = {"scene": scene}
            for m, c in counts.items():
                totals[m] = totals[m] + c
                row[m] = {g: 100.0 * c.rate(g) for g in ("bg", "fg", "all")}
            per_image.append(row)
            if maps_dir is not None:
                _write_maps(maps_dir, scene, images, maps)
    if maps_dir is not None:
        _write_strips(maps_dir, maps)
    return {"task": task, "images": len(per_image), "interpolate": interpolate, "gt": gt,
            "metrics": {m: c.as_dict() for m, c in totals.items()}, "per_image": per_image}


def _d2_possible(root, pred_file, pred_dir, gt: str = "occ") -> bool:
    """D2 joins the disparity table when the GT has disp_occ_1 (disp_noc_1) and the prediction
    a frame-t+1 disparity (a disp_1/ folder, or the motion fields of a preds.h5)."""
    if not (sfgt.gt_dir(root) / f"disp_{gt}_1").is_dir():
        return False
    if pred_dir is not None:
        return (Path(pred_dir) / "disp_1").is_dir()
    if pred_file is None or not Path(pred_file).is_file():
        return False
    try:
        with PredictionFile(pred_file) as f:
            return all(f.has(n) for n in ("depth", "K", "baseline", "T_src_tgt"))
    except KittiPrepError:  # reported properly when the file is opened for the evaluation
        return False


def _image_counts(gt, est, metric_names, interpolate, want_images):
    from kitti_prep.evaluate import colormaps

    counts, cmp = image_counts(gt, est, metric_names, interpolate)
    images = {}
    if want_images:
        if "D1" in counts:
            images["D1"] = colormaps.disparity_error_image(
                gt["disp_occ_0"], gt["disp_occ_0_valid"], cmp["disp_0"], gt.get("disp_noc_0_valid"))
        if "D2" in counts:
            images["D2"] = colormaps.disparity_error_image(
                gt["disp_occ_1"], gt["disp_occ_1_valid"], cmp["disp_1"], gt.get("disp_noc_1_valid"))
        if "Fl" in counts:
            images["Fl"] = colormaps.flow_error_image(gt["flow_occ"], gt["flow_occ_valid"],
                                                      cmp["flow"], gt.get("flow_noc_valid"))
        if "SF" in counts:
            images["SF"] = colormaps.scene_flow_error_image(gt, cmp)
    return counts, images


def _write_maps(maps_dir, scene, images, maps):
    from kitti_prep.io.images import write_png

    for name, image in images.items():
        write_png(Path(maps_dir) / name / f"{scene}_10.png", image)
        if len(maps[name]) < STRIP_IMAGES:
            maps[name].append(image)


def _write_strips(maps_dir, maps):
    from kitti_prep.evaluate.colormaps import make_strip
    from kitti_prep.io.images import write_png

    for name, images in maps.items():
        if images:
            write_png(Path(maps_dir) / f"{name}_strip.png", make_strip(images))


def _progress(items, enabled, desc):
    if not enabled:
        return items
    from tqdm import tqdm

    return tqdm(items, desc=desc, unit="img")


def evaluate_depth(root: str | Path, pred_file: str | Path | None = None,
                   pred_dir: str | Path | None = None, min_depth: float | None = None,
                   max_depth: float | None = None, median_scaling: bool = False,
                   progress: bool = False) -> dict:
    """Depth metrics against ``disp_occ_0`` converted to depth with each scene's calibration.

    GT depth is ``fx * b / d`` with ``fx`` and the baseline of the scene's
    ``calib_cam_to_cam/NNNNNN.txt`` (or, where that file is absent, of the prediction). The
    prediction's depth is its ``depth`` map (preds.h5) or ``fx * b / disp_0`` (result folder;
    no interpolation: a missing estimate counts as the far cap). Caps: see
    :mod:`kitti_prep.evaluate.depth`.

    Returns:
        The metrics (:meth:`DepthAccumulator.result`) plus ``"images"`` and ``"calibration"``
        (which source gave fx and b).

    Raises:
        ConfigError: not exactly one source. DataLayoutError: missing GT or, for a result folder,
            missing calibration. CorruptFileError / ShapeError as for the outliers.
    """
    from kitti_prep.errors import DataLayoutError
    from kitti_prep.evaluate.depth import MAX_DEPTH, MIN_DEPTH, DepthAccumulator, disparity_to_depth

    acc = DepthAccumulator(MIN_DEPTH if min_depth is None else min_depth,
                           MAX_DEPTH if max_depth is None else max_depth, median_scaling)
    sources = set()
    names = ("disp_0",)
    with _sources(pred_file, pred_dir, names, depth=True) as items:
        if not items:
            raise ConfigError("the predictions hold no image to evaluate")
        sfgt.preflight(root, [s for s, _ in items], ("disp_occ_0",))
        for scene, load in _progress(items, progress, "evaluate depth"):
            gt = sfgt.load_gt(root, scene, ("disp_occ_0",))
            est, fx, b = load(_gt_size(gt))
            calib = sfgt.load_calib(root, scene)
            if calib is not None:
                fx, b = calib.fx, calib.baseline
                sources.add("calib_cam_to_cam")
            elif fx is None or b is None:
                raise DataLayoutError(f"depth of scene {scene} needs its calibration "
                                      f"{sfgt.calib_path(root, scene)} (fx and baseline)")
            else:
                sources.add("prediction")
            if "disp_0" in est:
                est["depth"] = disparity_to_depth(est["disp_0"], est["disp_0_valid"], fx, b)
                est["depth"][~est["disp_0_valid"]] = np.nan
            gt_depth = disparity_to_depth(gt["disp_occ_0"], gt["disp_occ_0_valid"], fx, b)
            acc.add(gt_depth, gt["disp_occ_0_valid"], est["depth"])
    return {**acc.result(), "calibration": sorted(sources)}


_TRACK_KEY = re.compile(r"^(?P<seq>[^/]+)/(?P<frame>\d+)$")


def evaluate_boxes(pred_file: str | Path, tracking_root: str | Path, sequence: str | None = None,
                   pred_sequence: str | None = None, types: tuple[str, ...] | None = None,
                   min_iou: float | None = None, pairs: list[str] | None = None) -> dict:
    """Average bird's-view and 3D IoU of tracking boxes moved by the predicted object motions.

    Matching of predictions to tracking frames: a ``preds.h5`` key ``"<seq>/<frame:010d>"``
    is tracking frame ``t = int(frame)`` of sequence ``sequence`` when ``<seq>`` equals
    ``pred_sequence`` (default: ``sequence`` itself, e.g. ``"0001/0000000010"``); other keys are
    ignored. With ``sequence=None`` every key whose ``<seq>`` is a 4-digit tracking sequence is
    scored, all sequences at once (the ``flow2015_tracking`` split's predictions). ``pairs``
    limits the scored keys to a list (the split's pairs, :func:`~kitti_prep.evaluate.box_pairs.
    pair_keys`) and reports the pairs without a prediction. Boxes of frame t are moved by
    ``pseudo_motion[k-1, 1]`` and compared with the labels of frame t+1 (see
    :mod:`kitti_prep.evaluate.box_motion`).

    Returns:
        :func:`~kitti_prep.evaluate.box_motion.summarize` plus ``frames`` (evaluated frames, the
        temporal pairs ``t, t+1``), ``keys`` (their prediction keys), ``sequence`` (None when
        all), ``per_sequence`` (``{seq: {"frames", "labels", "matched"}}``) and, with ``pairs``,
        ``pairs_in_set`` and ``missing_pairs``.

    Rows that ``predict`` stored at the shard's size are resized to the size of their
    ``image_02`` frame (which must then exist).

    Raises:
        DataLayoutError: labels or calibration missing. CorruptFileError: the predictions lack
            ``instances``, ``instance_class`` or ``pseudo_motion``. ConfigError: no prediction key
            belongs to the sequence (or to any tracking sequence / pair), or ``pred_sequence``
            without ``sequence``.
    """
    from kitti_prep.evaluate import box_motion

    if sequence is None and pred_sequence:
        raise ConfigError(f"pred_sequence {pred_sequence!r} needs the tracking sequence it stands "
                          "for (--sequence SSSS)")
    want = None if sequence is None else (pred_sequence or sequence)
    wanted_keys = None if pairs is None else set(pairs)
    options = _box_options(types, min_iou)
    labels = _TrackingLabels(tracking_root)
    if sequence is not None:
        labels(sequence)
    matches, info, frames, keys = [], {"labels": 0, "instances": 0, "matched": 0}, [], []
    per_sequence: dict[str, dict] = {}
    with PredictionFile(pred_file) as f:
        f.require(("instances", "instance_class", "pseudo_motion"), "the box evaluation")
        for i, key in enumerate(f.keys):
            frame = _tracking_frame(key, sequence, want, wanted_keys)
            if frame is None:
                continue
            seq, t = frame
            seq_labels = labels(seq)  # first: missing labels are reported before the row is read
            frame_matches, frame_info = _evaluate_box_frame(f[i], key, tracking_root, seq, t,
                                                            seq_labels, options)
            matches += frame_matches
            _add_frame_info(info, per_sequence, seq, frame_info)
            frames.append(t)
            keys.append(key)
    if not frames:
        raise _no_box_frames(pred_file, want, wanted_keys)
    out = {**box_motion.summarize(matches, info), "frames": frames, "keys": keys,
           "sequence": sequence, "per_sequence": per_sequence}
    if wanted_keys is not None:
        out["pairs_in_set"] = len(wanted_keys)
        out["missing_pairs"] = sorted(wanted_keys - set(keys))
    return out


def _box_options(types: tuple[str, ...] | None, min_iou: float | None) -> dict:
    """Keyword arguments of :func:`~kitti_prep.evaluate.box_motion.evaluate_frame`.

    Args:
        types: tracking label types scored, or None for box_motion's default (the rigid ones).
        min_iou: the 2D matching threshold, or None for box_motion's default.

    Returns:
        ``{"types": tuple, "min_iou": float}`` with only the options that were given.
    """
    options = {}
    if types is not None:
        options["types"] = tuple(types)
    if min_iou is not None:
        options["min_iou"] = float(min_iou)
    return options


class _TrackingLabels:
    """Tracking labels by sequence, read (after a layout preflight) the first time one is asked.

    Calling the object with a sequence id (``"0001"``) returns
    :func:`~kitti_prep.io.tracking.labels_by_frame` of its ``label_02/SSSS.txt``:
    ``{frame: [label, ...]}``.

    Raises:
        DataLayoutError: the sequence's labels or calibration are missing (on the first call).
    """

    def __init__(self, tracking_root: str | Path):
        self._root = tracking_root
        self._by_sequence: dict[str, dict] = {}

    def __call__(self, seq: str) -> dict:
        from kitti_prep.io import tracking

        if seq not in self._by_sequence:
            tracking.preflight(self._root, seq)
            self._by_sequence[seq] = tracking.labels_by_frame(
                tracking.read_tracking_labels(tracking.label_path(self._root, seq)))
        return self._by_sequence[seq]


def _tracking_frame(key: str, sequence: str | None, want: str | None,
                    wanted_keys: set[str] | None) -> tuple[str, int] | None:
    """The tracking frame a prediction key stands for, or None when the key is not scored.

    Args:
        key: a ``preds.h5`` key, ``"<seq>/<frame>"``.
        sequence: the tracking sequence evaluated, or None for every 4-digit sequence.
        want: the ``<seq>`` that stands for ``sequence`` in the keys (None with ``sequence``).
        wanted_keys: the only keys scored (the split's pairs), or None for all.

    Returns:
        ``(tracking sequence, frame index t)``, or None.
    """
    m = _TRACK_KEY.match(key)
    if m is None or (wanted_keys is not None and key not in wanted_keys):
        return None
    if want is not None and m.group("seq") != want:
        return None
    if want is None and not re.fullmatch(r"\d{4}", m.group("seq")):
        return None
    seq = sequence if want is not None else m.group("seq")
    return seq, int(m.group("frame"))


def _evaluate_box_frame(pred, key: str, tracking_root: str | Path, seq: str, t: int,
                        seq_labels: dict, options: dict) -> tuple[list, dict]:
    """Score the boxes of tracking frame ``t`` moved by one prediction against frame ``t+1``.

    Args:
        pred: the prediction row of ``key`` (:class:`~kitti_prep.evaluate.predictions.Prediction`:
            ``instances`` (H, W) uint8, ``pseudo_motion`` (M, 2, 4, 4) float, whose ``[:, 1]``
            takes instance points from camera t to t+1); a row at the shard's size is resized to
            its ``image_02`` frame's size.
        key: its ``preds.h5`` key, for messages.
        tracking_root: the tracking split root.
        seq: the tracking sequence id.
        t: the frame index.
        seq_labels: the sequence's labels, ``{frame: [label, ...]}``.
        options: :func:`_box_options`.

    Returns:
        :func:`~kitti_prep.evaluate.box_motion.evaluate_frame`'s ``(matches, info)``.

    Raises:
        DataLayoutError: a shard-size row whose image is missing.
    """
    from kitti_prep.evaluate import box_motion

    pred = _native_box_prediction(pred, key, tracking_root, seq, t)
    return box_motion.evaluate_frame(
        pred.instances, pred.instance_class, pred.pseudo_motion[:, 1],
        seq_labels.get(t, []), seq_labels.get(t + 1, []),
        None if pred.T_src_tgt is None else pred.T_src_tgt[1], **options)


def _native_box_prediction(pred, key: str, tracking_root: str | Path, seq: str, t: int):
    """The prediction at its image's native size (a row stored at the shard's size is resized).

    Raises:
        DataLayoutError: the row is at the shard's size and ``image_02`` of frame ``t`` is missing.
    """
    from kitti_prep.errors import DataLayoutError
    from kitti_prep.io import tracking
    from kitti_prep.io.images import png_size

    if pred.native:
        return pred
    image = tracking.image_path(tracking_root, seq, t)
    if not image.is_file():
        raise DataLayoutError(f"prediction {key} is at the shard's size; its image "
                              f"{image} is needed to know the native size")
    return resize_prediction(pred, png_size(image))


def _add_frame_info(info: dict, per_sequence: dict[str, dict], seq: str, frame_info: dict) -> None:
    """Add one frame's counts to the totals ``info`` and to its sequence's row (in place).

    Args:
        info: ``{"labels", "instances", "matched"}`` totals over all frames.
        per_sequence: ``{seq: {"frames", "labels", "matched"}}``; a new sequence gets a row.
        seq: the frame's tracking sequence.
        frame_info: the frame's counts from :func:`~kitti_prep.evaluate.box_motion.evaluate_frame`.
    """
    for k in info:
        info[k] += frame_info[k]
    row = per_sequence.setdefault(seq, {"frames": 0, "labels": 0, "matched": 0})
    row["frames"] += 1
    row["labels"] += frame_info["labels"]
    row["matched"] += frame_info["matched"]


def _no_box_frames(pred_file: str | Path, want: str | None,
                   wanted_keys: set[str] | None) -> ConfigError:
    """The error for predictions with no key to score, naming the key form that was expected."""
    if wanted_keys is not None:
        return ConfigError(f"no prediction key in {pred_file} is one of the {len(wanted_keys)} "
                           f"pairs (keys must read 'SSSS/<frame:010d>'; predict on the "
                           f"flow2015_tracking shards)")
    if want is None:
        return ConfigError(f"no prediction key in {pred_file} belongs to a tracking sequence "
                           f"(keys must read 'SSSS/<frame:010d>' with a 4-digit SSSS)")
    return ConfigError(f"no prediction key in {pred_file} belongs to tracking sequence {want} "
                       f"(keys must read '{want}/<frame:010d>'; use --pred-sequence to name "
                       f"another sequence id)")
