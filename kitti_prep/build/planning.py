"""Planning a build: where the split lives, its sequences (after a preflight) and its tasks.

A build lists the split's sequences with the reader its pipeline names (after a preflight of
the whole tree), then cuts them into tasks of about ``frames_per_shard`` frames: one sequence,
a chunk of a long one, or several short ones packed together.
"""

from __future__ import annotations

import os
from pathlib import Path

from kitti_prep.stages.pipeline_config import PipelineConfig
from kitti_prep.errors import ConfigError, DataLayoutError
from kitti_prep.sample import SequenceSpec

DEFAULT_SUBDIRS = {"flow2015": "scene_flow", "flow2015_multiview": "scene_flow", "raw": "raw",
                   "odometry": "odometry", "tracking": "tracking", "flow2015_tracking": "",
                   "eigen_test": "raw"}
"""The folder under ``$KITTI_ROOT`` of each reader's split."""

TaskParts = list[tuple[SequenceSpec, int, int]]
"""The frames of one task: ``(sequence spec, first frame position, end position)`` slices."""


def default_root(split_reader: str) -> Path:
    """The split's root under ``$KITTI_ROOT`` (DataLayoutError when the variable is unset)."""
    base = os.environ.get("KITTI_ROOT")
    if not base:
        raise DataLayoutError(
            "no --root given and KITTI_ROOT is not set; point --root at the split's folder "
            "(see data/README.md)")
    return Path(base) / DEFAULT_SUBDIRS[split_reader]


def list_sequences(config: PipelineConfig, root: Path) -> list[SequenceSpec]:
    """Preflight the split's tree, then list its sequences with the reader named in ``config``."""
    import inspect

    from kitti_prep.io import eigen_test, flow2015, flow2015_tracking, odometry, raw, tracking_split

    preflight, lister = {
        "flow2015": (flow2015.preflight, flow2015.sequences),
        "flow2015_multiview": (flow2015.multiview_preflight, flow2015.multiview_sequences),
        "raw": (raw.preflight, raw.sequences),
        "odometry": (odometry.preflight, odometry.sequences),
        "tracking": (tracking_split.preflight, tracking_split.sequences),
        "flow2015_tracking": (flow2015_tracking.preflight, flow2015_tracking.sequences),
        "eigen_test": (eigen_test.preflight, eigen_test.sequences),
    }[config.reader]
    opts = dict(config.reader_options)
    valid = set(inspect.signature(lister).parameters) - {"root"}
    unknown = sorted(set(opts) - valid)
    if unknown:
        raise ConfigError(f"pipeline {config.name} [reader_options]: unknown key(s) "
                          f"{', '.join(unknown)}; valid keys are {', '.join(sorted(valid))}")
    accepted = set(inspect.signature(preflight).parameters)
    preflight(root, **{k: v for k, v in opts.items() if k in accepted})
    return lister(root, **opts)


def plan_tasks(specs: list[SequenceSpec], frames_per_shard: int) -> list[TaskParts]:
    """Cut sequences into shard-sized tasks, in order.

    A sequence longer than ``frames_per_shard`` is cut into chunks of ``frames_per_shard + 2``
    frames that overlap by the two frames a window needs, so every centre lands in exactly one
    chunk; shorter sequences are packed together until a task holds ``frames_per_shard`` frames.
    """
    tasks: list[TaskParts] = []
    pack: TaskParts = []
    packed = 0
    for spec in specs:
        n = len(spec.frames)
        if n > frames_per_shard + 2:
            if pack:
                tasks.append(pack)
                pack, packed = [], 0
            for start in range(0, n - 2, frames_per_shard):
                tasks.append([(spec, start, min(start + frames_per_shard + 2, n))])
            continue
        if pack and packed + n > frames_per_shard:
            tasks.append(pack)
            pack, packed = [], 0
        pack.append((spec, 0, n))
        packed += n
    if pack:
        tasks.append(pack)
    return tasks


def check_gt_poses(config: PipelineConfig, specs: list[SequenceSpec]) -> None:
    """ConfigError when ground-truth ego-motion is asked for sequences without poses."""
    if (config.stage("egomotion") or {}).get("source") != "gt":
        return
    lacking = [s.sequence for s in specs if not any(f.pose is not None for f in s.frames)]
    if lacking:
        shown = ", ".join(lacking[:5]) + (f" and {len(lacking) - 5} more" if len(lacking) > 5 else "")
        raise ConfigError(
            f"egomotion source 'gt' needs ground-truth poses, but split {config.name} has none for "
            f"{len(lacking)} of {len(specs)} sequence(s) ({shown}); use --egomotion vo or none")
