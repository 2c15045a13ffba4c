"""The generator entry point: worlds -> renders -> official layout + exact GT + masks.

See :func:`generate`.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from kitti_prep.errors import ConfigError, ShapeError
from kitti_prep.synth import masks as mk
from kitti_prep.synth.groundtruth import GT_DIR, SequenceGT
from kitti_prep.synth.gt_store import SequenceGTWriter
from kitti_prep.synth.rig import FULL_SIZE, make_rig
from kitti_prep.synth.sequence import render_sequence
from kitti_prep.synth.textures import TextureBank
from kitti_prep.synth.worldgen import make_world
from kitti_prep.synth.write_flow2015 import Flow2015Writer
from kitti_prep.synth.write_linked import MIN_FRAMES as LINKED_MIN_FRAMES
from kitti_prep.synth.write_linked import LinkedWriter
from kitti_prep.synth.write_odometry import OdometryWriter
from kitti_prep.synth.write_raw import RawWriter
from kitti_prep.synth.write_tracking import TrackingWriter

WRITERS = {"raw": RawWriter, "flow2015": Flow2015Writer, "odometry": OdometryWriter,
           "tracking": TrackingWriter, "flow2015_tracking": LinkedWriter}
SPLITS = tuple(WRITERS)
DEFAULTS = {"raw": (1, 40), "flow2015": (4, 21), "odometry": (1, 40), "tracking": (1, 40),
            "flow2015_tracking": (2, 12)}
"""Default (sequences, frames) per split."""
_SPLIT_CODE = {"raw": 1, "flow2015": 2, "odometry": 3, "tracking": 4, "flow2015_tracking": 5}


@dataclass
class SynthReport:
    """What :func:`generate` wrote.

    Attributes:
        split, out, seed: the arguments.
        sequences: sequence ids written (as the readers name them).
        frames: frames per sequence (the training ones).
        sequence_frames: frames written per sequence, in the order of ``sequences`` (flow2015's
            testing scenes have at most 5).
        images: camera images rendered (flow2015 also copies frames 10/11 into data_scene_flow).
        detections: noisy detections written; clean_detections: clean ones.
        missed, spurious: noisy-mask statistics over all image entries of the mask files (GT
            objects with a clean mask but no noisy detection; detections of no object).
        cpu_s: CPU seconds of the whole run; render_cpu_s: CPU seconds spent rendering all
            cameras and writing the images and per-frame GT; per_frame_cpu_s: render_cpu_s per
            time step; mask_cpu_s: CPU seconds of the mask model and RLE encoding.
        files: every file written, relative to ``out`` (sorted).
    """

    split: str
    out: str
    seed: int
    sequences: list[str] = field(default_factory=list)
    frames: int = 0
    sequence_frames: list[int] = field(default_factory=list)
    images: int = 0
    detections: int = 0
    clean_detections: int = 0
    missed: int = 0
    spurious: int = 0
    cpu_s: float = 0.0
    render_cpu_s: float = 0.0
    mask_cpu_s: float = 0.0
    per_frame_cpu_s: float = 0.0
    files: list[str] = field(default_factory=list)

    def summary(self) -> dict:
        """The report as a JSON-ready dict without the file list."""
        d = dict(self.__dict__)
        d["n_files"] = len(d.pop("files"))
        return d


def _check(split, frames, sequences, mask_noise, size):
    if split not in WRITERS:
        raise ConfigError(f"unknown synthetic split {split!r}; choose one of {', '.join(SPLITS)}")
    n_seq, n_frames = DEFAULTS[split]
    n_seq = n_seq if sequences is None else int(sequences)
    n_frames = n_frames if frames is None else int(frames)
    if n_seq < 1:
        raise ConfigError(f"--sequences must be at least 1, got {n_seq}")
    if n_frames < 3:
        raise ConfigError(f"--frames must be at least 3 (a triplet), got {n_frames}")
    if split == "flow2015" and n_frames > 21:
        raise ConfigError(f"flow2015 scenes have at most 21 multiview frames, got --frames {n_frames}")
    if split == "odometry" and n_seq > 100:
        raise ConfigError(f"odometry sequence ids have two digits: at most 100 sequences, got {n_seq}")
    if split == "flow2015_tracking" and n_frames < LINKED_MIN_FRAMES:
        raise ConfigError(f"flow2015_tracking drives need at least {LINKED_MIN_FRAMES} frames (a "
                          f"tracking cut holding the planted pairs), got --frames {n_frames}")
    if split == "tracking" and n_seq > 10000:
        raise ConfigError(f"tracking sequence ids have four digits: at most 10000 sequences, got {n_seq}")
    if not np.isfinite(mask_noise) or mask_noise < 0:
        raise ConfigError(f"mask noise must be a finite number >= 0, got {mask_noise}")
    if len(size) != 2 or min(size) < 16:
        raise ShapeError(f"size must be (height, width) of at least 16 pixels, got {size!r}")
    return n_seq, n_frames


def _prepare_out(out: Path, overwrite: bool) -> None:
    """Create ``out`` empty, or refuse (see :func:`generate`)."""
    import shutil

    if out.exists() and not out.is_dir():
        raise ConfigError(f"synth --out {out} is a file; give a new or empty folder")
    if out.is_dir() and any(out.iterdir()):
        if not overwrite:
            raise ConfigError(f"synth --out {out} is not empty; a new tree would mix with what is "
                              "there: give a new or empty folder, or --overwrite to replace an "
                              "earlier synthetic tree")
        if not (out / "synth_gt").is_dir():
            raise ConfigError(f"synth --out {out} holds files that synth did not write (no "
                              "synth_gt/); --overwrite only replaces a synthetic tree")
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)


def generate(split: str, out: str | os.PathLike, *, seed: int = 0, frames: int | None = None,
             sequences: int | None = None, mask_noise: float = 1.0,
             size: tuple[int, int] = FULL_SIZE, progress: bool = False,
             sensor_noise: bool = True, testing: int | None = None,
             overwrite: bool = False) -> SynthReport:
    """Generate a synthetic KITTI split with exact ground truth and Mask R-CNN-like masks.

    Args:
        split: ``"raw"``, ``"flow2015"``, ``"odometry"``, ``"tracking"`` (training sequences
            with 3D box labels, see :mod:`kitti_prep.synth.write_tracking`) or
            ``"flow2015_tracking"`` (raw, tracking and scene flow trees cut from the same
            drives with the devkit mapping file, see :mod:`kitti_prep.synth.write_linked`).
        out: the split root to write: a new or empty folder (an earlier tree in it would mix
            with the new one), or with ``overwrite`` a folder holding an earlier synthetic tree.
        seed: random seed; the same arguments give byte-identical files.
        frames: frames per sequence (flow2015: multiview frames per scene, 3..21, a centred
            subset of 00..20 holding 09, 10, 11); default from :data:`DEFAULTS`.
        sequences: number of drives / scenes / sequences; default from :data:`DEFAULTS`.
        mask_noise: noise level of ``masks.json`` (0 = clean; ``masks_clean.json`` is always
            written too).
        size: image size (height, width); the intrinsics scale with it (375x1242 is KITTI's).
        progress: show a tqdm bar on stderr.
        sensor_noise: exposure drift and sensor noise on (False: noise-free images, for tests).
        testing: flow2015 only: testing scenes of up to 5 frames (08..12; images and
            calibration, no official GT; the ``flow2015_multiview`` split reads them); default
            ``max(1, sequences // 4)``.
        overwrite: delete the synthetic tree already in ``out`` first (only a folder that
            ``generate`` wrote: it holds ``synth_gt/``).

    Returns:
        A :class:`SynthReport`.

    Raises:
        ConfigError: unknown split or bad counts; ``out`` is a file, or a non-empty folder
            (without ``overwrite``, or not a synthetic tree); ShapeError: bad size.
    """
    n_seq, n_frames = _check(split, frames, sequences, float(mask_noise), size)
    cv2.setNumThreads(1)
    cpu0 = time.process_time()
    out = Path(out)
    _prepare_out(out, overwrite)
    rig = make_rig((int(size[0]), int(size[1])))
    writer = _make_writer(split, out, rig, n_seq, testing)
    writer.write_static()
    bank = TextureBank(seed)
    report = SynthReport(split=split, out=str(out), seed=int(seed), frames=n_frames)
    masks = mk.MaskSet(rig.size, mask_noise, seed)
    bar = _progress_bar(progress, writer, n_frames, split)
    render_cpu = mask_cpu = 0.0
    n_rendered = 0
    for k, name in enumerate(writer.sequence_names()):
        seq_render, seq_mask, n = _generate_sequence(
            writer, k, name, split=split, out=out, rig=rig, seed=seed, n_frames=n_frames,
            bank=bank, masks=masks, report=report, mask_noise=float(mask_noise),
            sensor_noise=sensor_noise, bar=bar)
        render_cpu += seq_render
        mask_cpu += seq_mask
        n_rendered += n
    if bar is not None:
        bar.close()
    masks.write(out, out / GT_DIR / split)
    report.detections = len(masks.noisy)
    report.clean_detections = len(masks.clean)
    report.cpu_s = time.process_time() - cpu0
    report.render_cpu_s = render_cpu
    report.mask_cpu_s = mask_cpu
    report.per_frame_cpu_s = render_cpu / max(n_rendered, 1)
    report.files = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file())
    return report


def _make_writer(split: str, out: Path, rig, n_seq: int, testing: int | None):
    """The layout writer of ``split`` (flow2015 also gets its testing scene count)."""
    if split == "flow2015":
        n_test = max(1, n_seq // 4) if testing is None else int(testing)
        if n_test < 0:
            raise ConfigError(f"testing scenes must be >= 0, got {n_test}")
        return Flow2015Writer(out, rig, n_seq, n_test)
    return WRITERS[split](out, rig, n_seq)


def _progress_bar(progress: bool, writer, n_frames: int, split: str):
    """A tqdm bar over every frame of every sequence, or None without ``progress``."""
    if not progress:
        return None
    from tqdm import tqdm

    total = sum(len(writer.frame_indices(n_frames, k)) for k in range(len(writer.sequence_names())))
    return tqdm(total=total, desc=f"synth {split}", unit="frame", leave=False)


def _generate_sequence(writer, k: int, name: str, *, split: str, out: Path, rig, seed: int,
                       n_frames: int, bank: TextureBank, masks: mk.MaskSet, report: SynthReport,
                       mask_noise: float, sensor_noise: bool, bar) -> tuple[float, float, int]:
    """Render sequence ``k`` and write its frames, ground truth and masks.

    Returns:
        ``(render_cpu_s, mask_cpu_s, frames)``: CPU seconds of rendering and writing, of the
        masks, and the number of frames rendered.
    """
    indices = writer.frame_indices(n_frames, k)
    world_seq, time_seq, sensor_seq, mask_seq = np.random.SeedSequence(
        [int(seed), _SPLIT_CODE[split], k]).spawn(4)
    times = writer.times(np.random.default_rng(time_seq), indices)
    world = make_world(np.random.default_rng(world_seq), float(times[-1]) + 1.0)
    ctx = writer.begin_sequence(k, world, times)
    image_paths = {i: writer.left_images(k, i)[0] for i in indices}
    gtw = SequenceGTWriter(out, split, name, world, rig, int(seed), image_paths)
    categories = {o.id: o.category for o in world.objects}
    mask_rngs = mask_seq.spawn(len(indices))
    frames_iter = render_sequence(world, bank, rig, indices, times, writer.cams, sensor_seq, sensor_noise)
    render_cpu = mask_cpu = 0.0
    t0 = time.process_time()
    for j, frame in enumerate(frames_iter):
        writer.write_frame(ctx, frame)
        gtw.add(frame, writer.timestamp_ns(ctx, frame.time))
        t1 = time.process_time()
        render_cpu += t1 - t0
        _add_masks(masks, report, writer, k, name, frame, world.part_object(), categories,
                   mask_noise, np.random.default_rng(mask_rngs[j]))
        mask_cpu += time.process_time() - t1
        if bar is not None:
            bar.update(1)
        t0 = time.process_time()
    gtw.close()
    writer.end_sequence(ctx, SequenceGT(gtw.folder))
    report.sequences.append(name)
    report.sequence_frames.append(len(indices))
    return render_cpu, mask_cpu, len(indices)


def _add_masks(masks: mk.MaskSet, report: SynthReport, writer, k: int, name: str, frame,
               part_object: np.ndarray, categories: dict[int, int], mask_noise: float,
               rng: np.random.Generator) -> None:
    """Add one frame's clean and noisy detections to ``masks`` and count them in ``report``."""
    obj_ids = part_object[frame.part]
    clean = mk.clean_detections(obj_ids, categories)
    noisy = mk.noisy_detections(clean, frame.outline_area, mask_noise, rng)
    rels = writer.left_images(k, frame.index)
    masks.add(rels, clean, noisy, name, frame.index)
    present = {d.object_id for d in noisy}
    report.missed += len(rels) * sum(1 for d in clean if d.object_id not in present)
    report.spurious += len(rels) * sum(1 for d in noisy if d.object_id < 0)
    report.images += len(frame.images)
