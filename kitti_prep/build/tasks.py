"""One build task end to end: its frames through the stages into one shard and its partial
manifest.

A task (:class:`BuildTask`) is plain picklable data, and :func:`run_task` is a module-level
function of it, so that it runs the same in this process, in a local process pool or on a Dask
worker (see :mod:`kitti_prep.build.executors`, which knows only that it calls a function of a
task). A task whose shard and partial manifest already exist with the right checksum and identity is
returned without work, so a killed build resumes where it stopped.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from kitti_prep.stages.pipeline_config import PipelineConfig, parse_pipeline
from kitti_prep.errors import KittiPrepError
from kitti_prep.sample import Frame, SequenceSpec


@dataclass
class BuildTask:
    """One unit of work: frames of one or more sequences that go into one shard.

    Attributes:
        index: task number; the shard is ``shard-{index:05d}.h5``.
        parts: ``(sequence spec, first frame position, end position)``: a slice of
            ``spec.frames``. Consecutive chunks of one sequence overlap by two frames.
        config: the resolved pipeline (``PipelineConfig.to_dict()``).
        config_hash: its hash, recorded with the shard.
        out: output folder.
        masks: COCO JSON of instance masks, or None.
        root: split root (for masks' relative file names).
        created: creation stamp written into the shard (fixed per build, so reruns are identical).
        masks_sha256: sha256 of the masks file (part of the task's identity), or None.
        content_hashes: identify input files by content sha256 instead of size and mtime.
    """

    index: int
    parts: list[tuple[SequenceSpec, int, int]]
    config: dict[str, Any]
    config_hash: str
    out: str
    root: str
    masks: str | None = None
    created: str = ""
    masks_sha256: str | None = None
    content_hashes: bool = False

    @property
    def shard_name(self) -> str:
        return f"shard-{self.index:05d}.h5"

    @property
    def n_frames(self) -> int:
        return sum(end - start for _, start, end in self.parts)

    @property
    def label(self) -> str:
        """What the task writes, for messages: ``"shard-00003.h5 in OUT"``."""
        return f"{self.shard_name} in {self.out}"


@dataclass
class TaskResult:
    """What a task reports back: its partial manifest (as a dict), frames decoded, reuse."""

    index: int
    partial: dict[str, Any]
    frames_decoded: int = 0
    reused: bool = False


def partial_path(out: Path, index: int) -> Path:
    """The partial manifest of task ``index`` in the output folder ``out``."""
    return out / f"shard-{index:05d}.json"


def task_frames(task: BuildTask) -> Iterator[Frame]:
    """The task's frames in order, with paths and no pixels (the decode stage reads them)."""
    for spec, start, end in task.parts:
        for fs in spec.frames[start:end]:
            yield Frame(
                sequence=spec.sequence, index=fs.index, calib=spec.calib,
                left_path=fs.left_path, right_path=fs.right_path,
                timestamp_ns=fs.timestamp_ns, pose=fs.pose,
                gt_paths=dict(fs.gt_paths), rel_path=fs.rel_path, grey=spec.grey,
            )


def reuse_result(task: BuildTask, identity: dict[str, Any],
                 warn: Callable[[str], None] | None) -> TaskResult | None:
    """The finished result of ``task`` if its shard and partial manifest are complete and were
    made from the same inputs (``identity``); a stale one is named in a ``warn`` line."""
    from kitti_prep.build.identity import identity_changes
    from kitti_prep.shards import Manifest, sha256_file

    out = Path(task.out)
    partial, shard = partial_path(out, task.index), out / task.shard_name
    if not (partial.is_file() and shard.is_file()):
        return None
    try:
        manifest = Manifest.read(partial)
    except KittiPrepError as exc:
        _say(warn, f"rebuilding {task.shard_name}: its partial manifest {partial.name} is "
                   f"unreadable ({exc})")
        return None
    if manifest.config_hash != task.config_hash or len(manifest.shards) != 1:
        return None
    if manifest.shards[0].sha256 != sha256_file(shard):
        _say(warn, f"rebuilding {task.shard_name}: its sha256 is not the one {partial.name} "
                   "recorded when it was written (the file was damaged or changed since)")
        return None
    stored = {k: v for k, v in manifest.identity.items() if k != "config"}
    changes = identity_changes(stored, identity)
    if changes:
        _say(warn, f"rebuilding {task.shard_name}: {', '.join(changes)} changed since it was built")
        return None
    return TaskResult(index=task.index, partial=manifest.to_dict(), reused=True)


def _say(warn: Callable[[str], None] | None, line: str) -> None:
    if warn is not None:
        warn(line)


def _mask_index(task: BuildTask, config: PipelineConfig) -> Any:
    """The task's instance masks (only what its alignment can use), or None without masks."""
    if not task.masks:
        return None
    from kitti_prep.instances.coco import MaskIndex
    from kitti_prep.instances.params import AlignParams

    rule = config.stage("instances")
    align = AlignParams.from_dict(rule) if rule is not None else None
    return MaskIndex(
        task.masks, task.root, classes=align.classes if align else None,
        score_min=align.score_min if align else None,
        only={fs.rel_path for spec, start, end in task.parts for fs in spec.frames[start:end]})


def run_task(task: BuildTask, warn: Callable[[str], None] | None = None,
             on_frame: Callable[[], None] | None = None) -> TaskResult:
    """Run one task end to end; write its shard and partial manifest, both atomically.

    Safe to call in another process: it takes and returns plain picklable data. A task whose
    outputs already exist and match (config hash, checksum, identity) returns them without work.

    Args:
        task: the task.
        warn: called with one line per skipped frame or stale shard (default: ignore).
        on_frame: called once per decoded frame (progress).

    Returns:
        The task's :class:`TaskResult`.

    Raises:
        ShardError: the output folder is full, read-only or forbidden (one line naming it).
    """
    from kitti_prep.build.output_folder import output_error

    try:
        return _run_task(task, warn, on_frame)
    except (OSError, RuntimeError) as exc:
        error = output_error(task.out, exc)
        if error is None:
            raise
        raise error from None


def _run_task(task: BuildTask, warn: Callable[[str], None] | None,
              on_frame: Callable[[], None] | None) -> TaskResult:
    import cv2

    from kitti_prep.build.identity import task_identity
    from kitti_prep.stages.runner import StageTimer, run
    from kitti_prep.stages.registry import TaskContext, make_stages

    cv2.setNumThreads(1)
    identity = task_identity(task, task.content_hashes)
    reused = reuse_result(task, identity, warn)
    if reused is not None:
        return reused
    config = parse_pipeline(task.config)
    decoded = [0]

    def count() -> None:
        decoded[0] += 1
        if on_frame is not None:
            on_frame()

    ctx = TaskContext(specs={s.sequence: s for s, _, _ in task.parts},
                      mask_index=_mask_index(task, config),
                      warn=warn or (lambda line: None), on_frame=count)
    timer = StageTimer()
    records = run(task_frames(task), make_stages(ctx, config.stages), timer)
    info, stats, instances = _write_shard(task, config, records, timer)
    partial = _partial_manifest(task, config, ctx, timer, info, stats, identity,
                                {"instances": {**instances, "dropped": dict(info.instance_drops)},
                                 "frames_decoded": decoded[0]})
    partial.write(partial_path(Path(task.out), task.index))
    return TaskResult(index=task.index, partial=partial.to_dict(), frames_decoded=decoded[0])


def _write_shard(task: BuildTask, config: PipelineConfig, records: Iterator, timer: Any):
    """Write the triplets of ``records`` into the task's shard.

    Returns:
        ``(ShardInfo, EgoMotionStats, {"triplets": N, "instances": M})``.
    """
    import numpy as np

    from kitti_prep.build.egomotion_stats import EgoMotionStats
    from kitti_prep.build.shard_attrs import egomotion_source, output_size, shard_attributes
    from kitti_prep.shards import ShardWriter

    stats = EgoMotionStats(vs_gt=egomotion_source(config) != "gt")
    instances = {"triplets": 0, "instances": 0}
    with ShardWriter(Path(task.out) / task.shard_name,
                     attrs=shard_attributes(config, task.config_hash, task.created),
                     compression=config.shards["compression"],
                     compression_opts=config.shards.get("compression_opts"),
                     image_size=output_size(config)) as writer:
        for triplet in records:
            t0 = time.perf_counter()
            writer.add(triplet)
            timer.add("write", time.perf_counter() - t0)
            stats.add(triplet)
            instances["triplets"] += 1
            instances["instances"] += int(np.count_nonzero(triplet.instance_class))
    return writer.info, stats, instances


def _partial_manifest(task: BuildTask, config: PipelineConfig, ctx: Any, timer: Any, info: Any,
                      stats: Any, identity: dict[str, Any], facts: dict[str, Any]) -> Any:
    """The task's partial :class:`kitti_prep.shards.Manifest` (one shard)."""
    from kitti_prep.build.shard_attrs import egomotion_source
    from kitti_prep.shards import Manifest, ShardEntry

    return Manifest(
        split=config.name, config_hash=task.config_hash,
        shards=[ShardEntry.from_info(info)],
        skipped_frames=ctx.skipped_frames, skipped_triplets=ctx.skipped_triplets,
        timings={k: round(v, 4) for k, v in timer.exclusive().items()},
        egomotion_source=egomotion_source(config),
        egomotion_quality=stats.quality(),
        info={**facts, **stats.vs_gt_info()},
        identity={**identity, "config": task.config},
    )
