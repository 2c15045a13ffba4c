"""Write raw, scene flow 2015 and tracking trees cut from the same synthetic recordings.

The synthetic counterpart of the KITTI benchmarks' relation to the raw drives, for the
``flow2015_tracking`` split (``kitti-prep synth --split flow2015_tracking``)::

    <out>/raw/2011_09_26/...                       every drive, every frame (see write_raw)
    <out>/tracking/training/                       sequence k = drive k, frames [o_k, o_k + n_k)
      image_02/, image_03/, calib/, label_02/      (see write_tracking), renumbered from 0
      oxts/SSSS.txt                                the drive's oxts packets of those frames
    <out>/scene_flow/data_scene_flow/training/
      image_2/NNNNNN_10.png, _11.png, image_3/     scene images: raw frames f and f + 1
    <out>/scene_flow/devkit/mapping/train_mapping.txt

Drive k (N frames) gives tracking sequence ``k:04d`` with offset ``o_k = 1 + k % 2`` and
``n_k = N - o_k - 1`` frames, and scene flow scenes ``5k .. 5k + 4``:

* ``5k``: an empty mapping line (a recording that is not public), no images;
* ``5k + 1``: raw frame ``o_k + 1`` (tracking frames 1, 2: a pair);
* ``5k + 2``: raw frame ``o_k + n_k // 2`` (a pair);
* ``5k + 3``: raw frame ``o_k + n_k - 1`` (image 11 lies past the tracking sequence: no pair);
* ``5k + 4``: raw frame ``o_k - 1`` (before the tracking sequence: no pair).

:func:`planted_pairs` lists the pairs. Images of the three trees are the same PNG bytes.
Masks (``<out>/masks.json``) name each image relative to ``<out>``, so they serve the split
whose root is ``<out>``. Scene flow ground truth is not written (the box evaluation does not
use it).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from kitti_prep.io._text import write_text_atomic
from kitti_prep.io.images import write_png
from kitti_prep.io.raw_mapping import write_train_mapping
from kitti_prep.synth import rig as rg
from kitti_prep.synth.sequence import RenderedFrame
from kitti_prep.synth.write_raw import RawWriter
from kitti_prep.synth.write_tracking import TrackingWriter

MIN_FRAMES = 8
"""Fewest frames per drive: a tracking cut of at least 5 frames holding both planted pairs."""
SCENES_PER_DRIVE = 5
SCENE_FLOW = "scene_flow/data_scene_flow/training"
MAPPING = "scene_flow/devkit/mapping/train_mapping.txt"


def cut(k: int, n_frames: int) -> tuple[int, int]:
    """``(offset, frames)`` of tracking sequence k in drive k of ``n_frames`` frames."""
    offset = 1 + k % 2
    return offset, n_frames - offset - 1


def scene_frames(k: int, n_frames: int) -> list[int | None]:
    """Raw frame of image 10 of scenes ``5k .. 5k + 4`` (None: not public)."""
    o, n = cut(k, n_frames)
    return [None, o + 1, o + n // 2, o + n - 1, o - 1]


def planted_pairs(n_drives: int, n_frames: int) -> list[tuple[int, str, int]]:
    """The ``(scene, tracking sequence, tracking frame t)`` pairs planted in the trees."""
    out = []
    for k in range(n_drives):
        o, n = cut(k, n_frames)
        out += [(5 * k + 1, f"{k:04d}", 1), (5 * k + 2, f"{k:04d}", n // 2)]
    return out


class LinkedWriter:
    """Writes the three trees of the module docstring; one drive per sequence."""

    split = "flow2015_tracking"
    cams = (0, 1, 2, 3)

    def __init__(self, out: Path, rig: rg.Rig, n_sequences: int):
        self.out = Path(out)
        self.raw = RawWriter(self.out / "raw", rig, n_sequences)
        self.tracking = TrackingWriter(self.out / "tracking", rig, n_sequences)
        self.n_frames = 0

    def sequence_names(self) -> list[str]:
        return self.raw.sequence_names()

    def frame_indices(self, n_frames: int, k: int = 0) -> list[int]:
        return self.raw.frame_indices(n_frames, k)

    def times(self, rng: np.random.Generator, indices: list[int]) -> np.ndarray:
        return self.raw.times(rng, indices)

    def _scenes(self, k: int, index: int) -> list[tuple[int, int]]:
        """``(scene, 10 or 11)`` of the scene images that raw frame ``index`` of drive k is."""
        out = []
        for j, f in enumerate(scene_frames(k, self.n_frames)):
            if f is not None and index in (f, f + 1):
                out.append((SCENES_PER_DRIVE * k + j, 10 + index - f))
        return out

    def left_images(self, k: int, index: int) -> list[str]:
        names = ["raw/" + self.raw.left_images(k, index)[0]]
        o, n = cut(k, self.n_frames)
        if o <= index < o + n:
            names.append("tracking/" + self.tracking.left_images(k, index - o)[0])
        names += [f"{SCENE_FLOW}/image_2/{s:06d}_{j}.png" for s, j in self._scenes(k, index)]
        return names

    def write_static(self) -> None:
        self.raw.write_static()

    def begin_sequence(self, k: int, world, times: np.ndarray) -> dict:
        # every drive has the same frames; set here as well as for drive 0, because a worker
        # process of generate() may begin with any drive
        self.n_frames = len(times)
        if k == 0:
            entries = []
            for d, drive in enumerate(self.raw.drives):
                entries += [None if f is None else (drive, f)
                            for f in scene_frames(d, self.n_frames)]
            write_train_mapping(self.out / MAPPING, entries)
        o, n = cut(k, self.n_frames)
        return {"k": k, "offset": o, "frames": n,
                "raw": self.raw.begin_sequence(k, world, times),
                "tracking": self.tracking.begin_sequence(k, world, times[o:o + n])}

    def timestamp_ns(self, ctx: dict, t: float) -> int:
        return self.raw.timestamp_ns(ctx["raw"], t)

    def write_frame(self, ctx: dict, frame: RenderedFrame) -> None:
        self.raw.write_frame(ctx["raw"], frame)
        o, n = ctx["offset"], ctx["frames"]
        if o <= frame.index < o + n:
            self.tracking.write_frame(ctx["tracking"], replace(frame, index=frame.index - o))
        base = self.out / SCENE_FLOW
        for scene, j in self._scenes(ctx["k"], frame.index):
            write_png(base / "image_2" / f"{scene:06d}_{j}.png", frame.images[2])
            write_png(base / "image_3" / f"{scene:06d}_{j}.png", frame.images[3])

    def end_sequence(self, ctx: dict, gt) -> None:
        self.raw.end_sequence(ctx["raw"], gt)
        self.tracking.end_sequence(ctx["tracking"], gt)
        o, n = ctx["offset"], ctx["frames"]
        packets = ctx["raw"]["drive"] / "oxts" / "data"
        text = "".join((packets / f"{i:010d}.txt").read_text() for i in range(o, o + n))
        name = self.tracking.names[ctx["k"]]
        write_text_atomic(self.out / "tracking" / "training" / "oxts" / f"{name}.txt", text)
