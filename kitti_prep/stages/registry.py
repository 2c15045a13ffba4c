"""The named stages of a build: a plain dict from names to factories.

Every factory is called as ``factory(ctx, **params)`` and returns a stage
(``Iterator[record] -> Iterator[record]``, see :mod:`kitti_prep.stages.runner`). The records are
:class:`~kitti_prep.sample.Frame` up to ``triplets`` and :class:`~kitti_prep.sample.Triplet`
after it. The usual order is::

    decode -> egomotion -> triplets -> instances -> resize

``egomotion`` and ``instances`` run at native resolution (VO needs full-size images, mask
alignment works at the detector's resolution); ``resize`` brings frames, ``K`` and label maps
to the training size last.
"""

from __future__ import annotations

import inspect
from collections import OrderedDict
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from kitti_prep.errors import ConfigError, KittiPrepError, ShapeError
from kitti_prep.geometry import invert, resize_image, resize_labels, scale_intrinsics
from kitti_prep.stages.runner import Stage
from kitti_prep.sample import Frame, PairMotion, SequenceSpec, StereoCalib, Triplet, frame_key
from kitti_prep.stages.checks import no_params


@dataclass
class TaskContext:
    """What the stages of one task share: its sequences, masks, and the skip log.

    Attributes:
        specs: the task's sequences by id.
        mask_index: an object with ``masks_for(rel_path, image_hw)`` (a
            :class:`kitti_prep.instances.coco.MaskIndex`), or None.
        skipped_frames: ``[{"key", "file", "reason"}]`` frames that could not be used.
        skipped_triplets: ``[{"key", "reason"}]`` centres that could not form a triplet.
        warn: called with one line for each skipped item (the CLI prints it on stderr).
        on_frame: called once per decoded frame (progress).
    """

    specs: dict[str, SequenceSpec] = field(default_factory=dict)
    mask_index: Any = None
    skipped_frames: list[dict[str, str]] = field(default_factory=list)
    skipped_triplets: list[dict[str, str]] = field(default_factory=list)
    warn: Callable[[str], None] = lambda line: None
    on_frame: Callable[[], None] = lambda: None

    def skip_frame(self, frame: Frame, reason: str) -> None:
        frame.error = reason
        self.skipped_frames.append({"key": frame.key, "file": frame.left_path, "reason": reason})
        self.warn(f"skipped frame {frame.key}: {reason}")

    def skip_triplet(self, key: str, reason: str) -> None:
        self.skipped_triplets.append({"key": key, "reason": reason})


def _no_params(name: str, params: dict[str, Any], valid: tuple[str, ...] = ()) -> None:
    no_params(f"stage {name!r}", params, valid)


# ----------------------------------------------------------------------------------- decode
def _read_gt(name: str, path: str) -> dict[str, np.ndarray]:
    from kitti_prep.io import gt

    if name.startswith("disp"):
        disp, valid = gt.read_disparity(path)
        return {name: disp, f"{name}_valid": valid}
    if name.startswith("flow"):
        flow, valid = gt.read_flow(path)
        return {name: flow, f"{name}_valid": valid}
    if name == "obj_map":
        return {name: gt.read_obj_map(path)}
    raise ConfigError(f"no decoder for ground truth {name!r} ({path})")


def _decode_one(frame: Frame, gt: bool, mask_index: Any) -> Frame:
    """Decode one frame in place (pure I/O + checks; safe in a worker thread)."""
    from kitti_prep.io.images import read_rgb

    try:
        frame.left = read_rgb(frame.left_path, colour=not frame.grey)
        frame.right = read_rgb(frame.right_path, colour=not frame.grey)
        h, w = frame.calib.size
        for path, img in ((frame.left_path, frame.left), (frame.right_path, frame.right)):
            if img.shape[:2] != (h, w):
                raise ShapeError(
                    f"image {path} is {img.shape[1]}x{img.shape[0]} but its sequence "
                    f"{frame.sequence} is {w}x{h} (as its calibration says)")
        if gt and frame.gt_paths:
            frame.gt = {}
            for name, path in sorted(frame.gt_paths.items()):
                frame.gt.update(_read_gt(name, path))
        if mask_index is not None:
            frame.masks = mask_index.masks_for(frame.rel_path, (h, w))
    except KittiPrepError as exc:
        frame.left = frame.right = frame.gt = frame.masks = None
        frame.error = str(exc)
    return frame


def make_decode_stage(ctx: TaskContext, gt: bool = True, prefetch: int = 2) -> Stage:
    """Decode each frame once: left/right RGB, native ground truth, instance masks.

    ``prefetch`` frames are decoded ahead in that many threads (PNG decoding releases the GIL,
    so it overlaps with resizing and writing); 0 decodes in the calling thread. Frames come out
    in order. A frame that cannot be decoded (missing, truncated, wrong size) keeps ``error``
    and no pixels, is logged in ``ctx.skipped_frames`` and still flows on, so that the triplet
    stage sees the gap and the build goes on with the triplets that do not need it.
    """
    if not isinstance(prefetch, int) or prefetch < 0:
        raise ConfigError(f"stage 'decode': prefetch must be an integer >= 0, got {prefetch!r}")

    def finish(frame: Frame) -> Frame:
        ctx.on_frame()
        if frame.error:
            ctx.skip_frame(frame, frame.error)
        return frame

    def decode(frames: Iterator[Frame]) -> Iterator[Frame]:
        if prefetch == 0:
            for frame in frames:
                yield finish(_decode_one(frame, gt, ctx.mask_index))
            return
        from collections import deque
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(prefetch, thread_name_prefix="kp-decode") as pool:
            pending: deque = deque()
            for frame in frames:
                pending.append(pool.submit(_decode_one, frame, gt, ctx.mask_index))
                if len(pending) > prefetch:
                    yield finish(pending.popleft().result())
            while pending:
                yield finish(pending.popleft().result())

    return decode


# -------------------------------------------------------------------------------- egomotion
def _gt_motion(frames: Iterator[Frame]) -> Iterator[Frame]:
    prev: Frame | None = None
    for frame in frames:
        if (prev is not None and prev.sequence == frame.sequence and prev.index == frame.index - 1
                and prev.pose is not None and frame.pose is not None):
            frame.motion_from_prev = PairMotion(invert(frame.pose) @ prev.pose, source="gt")
        prev = frame
        yield frame


def make_egomotion_stage(ctx: TaskContext, source: str = "vo", **params: Any) -> Stage:
    """Camera motion between consecutive frames, from ``source``:

    - ``"gt"``: ground-truth poses of the split (odometry poses, raw oxts);
    - ``"vo"``: stereo visual odometry (:mod:`kitti_prep.odometry`), ``params`` go to it;
    - ``"none"``: no motion (identity, flagged not ok).
    """
    if source == "gt":
        _no_params("egomotion (source=gt)", params)
        return _gt_motion
    if source == "none":
        _no_params("egomotion (source=none)", params)
        return lambda frames: frames
    if source == "vo":
        from kitti_prep.odometry.stage import make_vo_stage

        return make_vo_stage(**params)
    raise ConfigError(f"stage 'egomotion': unknown source {source!r}; choose gt, vo or none")


# --------------------------------------------------------------------------------- triplets
def _motion_fields(triplet: Triplet) -> Triplet:
    prev, centre, nxt = triplet.frames
    back = None if prev is centre else centre.motion_from_prev  # (t-1) -> t
    fwd = None if nxt is centre else nxt.motion_from_prev       # t -> (t+1)
    T = np.tile(np.eye(4), (2, 1, 1))
    for i, (motion, invert_it) in enumerate(((back, True), (fwd, False))):
        if motion is None:
            continue
        T[i] = invert(motion.T_next_prev) if invert_it else motion.T_next_prev
        triplet.vo_inliers[i] = motion.inliers
        triplet.vo_rmse[i] = motion.rmse
        triplet.vo_ok[i] = motion.ok
    triplet.T_src_tgt = T
    sources = {m.source for m in (back, fwd) if m is not None}
    triplet.info["egomotion_source"] = "/".join(sorted(sources)) or "none"
    return triplet


def make_triplets_stage(ctx: TaskContext) -> Stage:
    """Yield (t-1, t, t+1) windows, never across a sequence boundary or a missing frame.

    Centres are limited to ``SequenceSpec.triplet_centres`` where a split sets them (scene flow
    2015: frame 10). A centre that exists but whose window lacks a frame is logged in
    ``ctx.skipped_triplets`` with the reason, except in a sequence with ``lone_centres``
    (``eigen_test``): there the centre stands in for a missing or unusable neighbour
    (``(t, t, t+1)``, ``(t-1, t, t)`` or ``(t, t, t)``) and only an unusable centre is logged.
    """

    seen: set[str] = set()  # centres emitted or logged

    def triplets(frames: Iterator[Frame]) -> Iterator[Triplet]:
        window: list[Frame] = []
        lone: list[Frame] = []  # the frames of a lone_centres sequence, emitted at its end
        for frame in frames:
            if window and window[-1].sequence != frame.sequence:
                _log_lost_centres(window[-1].sequence)
                window = []
            if lone and lone[-1].sequence != frame.sequence:
                yield from _emit_lone(lone)
                lone = []
            spec = ctx.specs.get(frame.sequence)
            if spec is not None and spec.lone_centres:
                lone.append(frame)
                continue
            window = (window + [frame])[-3:]
            yield from _emit(window)
        if window:
            _log_lost_centres(window[-1].sequence)
        yield from _emit_lone(lone)

    def _emit_lone(frames: list[Frame]) -> Iterator[Triplet]:
        if not frames:
            return
        by_index = {f.index: f for f in frames}
        for c in ctx.specs[frames[0].sequence].triplet_centres or ():
            centre = by_index.get(c)
            if centre is None or centre.key in seen:
                continue
            seen.add(centre.key)
            if centre.error:
                ctx.skip_triplet(centre.key, f"frame {centre.key} is unusable")
                continue
            prev, nxt = (by_index.get(i) for i in (c - 1, c + 1))
            prev = centre if prev is None or prev.error else prev
            nxt = centre if nxt is None or nxt.error else nxt
            yield _motion_fields(Triplet(frames=(prev, centre, nxt), gt=centre.gt))

    def _log_lost_centres(seq: str) -> None:
        spec = ctx.specs.get(seq)
        if spec is None or spec.triplet_centres is None:
            return
        present = {f.index for f in spec.frames}
        for c in spec.triplet_centres:
            key = frame_key(seq, c)
            if key not in seen and c in present:
                missing = [frame_key(seq, i) for i in (c - 1, c + 1) if i not in present]
                reason = "; ".join(f"frame {k} is missing" for k in missing) or "window incomplete"
                ctx.skip_triplet(key, reason)

    def _allowed(seq: str, index: int) -> bool:
        spec = ctx.specs.get(seq)
        return spec is None or spec.triplet_centres is None or index in spec.triplet_centres

    def _emit(window: list[Frame]) -> Iterator[Triplet]:
        if len(window) < 3:
            return
        a, b, c = window
        if not _allowed(b.sequence, b.index):
            return
        problems = []
        if a.index != b.index - 1:
            problems.append(f"frame {frame_key(b.sequence, b.index - 1)} is missing")
        if c.index != b.index + 1:
            problems.append(f"frame {frame_key(b.sequence, b.index + 1)} is missing")
        problems += [f"frame {f.key} is unusable" for f in window if f.error]
        seen.add(b.key)
        if problems:
            ctx.skip_triplet(b.key, "; ".join(problems))
            return
        yield _motion_fields(Triplet(frames=(a, b, c), gt=b.gt))

    return triplets


# -------------------------------------------------------------------------------- instances
def make_instances_stage(ctx: TaskContext, **params: Any) -> Stage:
    """Align instance masks across the triplet
    (:func:`kitti_prep.instances.stage.make_align_stage`); a no-op when the build has no masks
    (the parameters are checked all the same)."""
    if ctx.mask_index is None:
        from kitti_prep.instances.params import AlignParams  # validate params all the same

        AlignParams.from_dict(params)
        return lambda triplets: triplets
    from kitti_prep.instances.stage import make_align_stage

    return make_align_stage(**params)


# ----------------------------------------------------------------------------------- resize
def make_resize_stage(ctx: TaskContext, size: tuple[int, int] = (192, 640)) -> Stage:
    """Resize images (area), ``K`` (pixel-centre rule) and label maps (nearest) to ``size``.

    Ground truth stays at native size; the native ``K`` and size travel in
    ``frame.calib_native``. Each frame is resized once even though it appears in up to
    three triplets.
    """
    if len(size) != 2 or min(size) <= 0:
        raise ConfigError(f"stage 'resize': size must be [height, width], got {size!r}")
    size = (int(size[0]), int(size[1]))
    cache: OrderedDict[str, Frame] = OrderedDict()

    def resized(frame: Frame) -> Frame:
        if frame.key in cache:
            return cache[frame.key]
        K = scale_intrinsics(frame.calib.K, frame.calib.size, size)
        out = replace(
            frame,
            left=resize_image(frame.left, size),
            right=resize_image(frame.right, size),
            calib=StereoCalib(K=K, baseline=frame.calib.baseline, size=size),
            masks=None,
            calib_native=frame.calib,
        )
        cache[frame.key] = out
        while len(cache) > 3:
            cache.popitem(last=False)
        return out

    def resize(triplets: Iterator[Triplet]) -> Iterator[Triplet]:
        for t in triplets:
            instances = None if t.instances is None else resize_labels(t.instances, size)
            gt = t.gt if t.gt is None else {**t.gt, "K_native": t.frames[1].calib.K}
            yield replace(t, frames=tuple(resized(f) for f in t.frames), instances=instances, gt=gt)

    return resize


def make_depth_gt_stage(ctx: TaskContext, source: str = "velodyne",
                        annotated_root: str | None = None) -> Stage:
    """Sparse depth of frame t in ``gt/depth_gt`` (off by default;
    :mod:`kitti_prep.stages.depth_gt`)."""
    from kitti_prep.stages.depth_gt import make_depth_gt_stage as make

    return make(ctx, source=source, annotated_root=annotated_root)


PIPELINE_STAGES: dict[str, Callable[..., Stage]] = {
    "decode": make_decode_stage,
    "egomotion": make_egomotion_stage,
    "triplets": make_triplets_stage,
    "depth_gt": make_depth_gt_stage,
    "instances": make_instances_stage,
    "resize": make_resize_stage,
}


def make_stages(ctx: TaskContext, specs: list[dict[str, Any]]) -> list[tuple[str, Stage]]:
    """Instantiate the stages ``[{"name": ..., **params}]`` of a pipeline for one task.

    Raises:
        ConfigError: an unknown stage name or parameter (the valid ones are listed).
    """
    out = []
    for spec in specs:
        name = spec.get("name")
        if name not in PIPELINE_STAGES:
            raise ConfigError(
                f"unknown stage {name!r}; valid stages are {', '.join(PIPELINE_STAGES)}")
        params = {k: v for k, v in spec.items() if k != "name"}
        factory = PIPELINE_STAGES[name]
        sig = inspect.signature(factory)
        if not any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values()):
            _no_params(name, {k: v for k, v in params.items() if k not in sig.parameters},
                       tuple(p for p in sig.parameters if p != "ctx"))
        out.append((name, factory(ctx, **params)))
    return out
