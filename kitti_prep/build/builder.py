"""``build(config, root, out) -> BuildReport``: the library entry point of kitti-prep (also
reachable as ``kitti_prep.build``).

A build lists the split's sequences (after a preflight of the whole tree) and cuts them into
tasks (:mod:`kitti_prep.build.planning`), runs each task's stages and writes one shard per task
(:mod:`kitti_prep.build.tasks`), then merges the per-task manifests into ``manifest.json`` with the
split's facts (:mod:`kitti_prep.build.split_facts`, :mod:`kitti_prep.build.subsets`). Tasks share
nothing but the read-only input tree, so they run the same in this process, in a local process pool
(``workers > 1``) or on any ``concurrent.futures`` executor (e.g. a Dask client's; see
:mod:`kitti_prep.build.executors`). A task whose shard and partial manifest already exist with the
right checksum and config is skipped, so a killed build resumes where it stopped.
"""

from __future__ import annotations

import concurrent.futures as cf
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from kitti_prep.stages.pipeline_config import PipelineConfig, check_pipeline, load_pipeline
from kitti_prep.errors import ConfigError, DataLayoutError
from kitti_prep.build.planning import check_gt_poses, default_root, list_sequences, plan_tasks
from kitti_prep.sample import SequenceSpec


@dataclass
class BuildReport:
    """Summary of a build.

    Attributes:
        out: the shard folder.
        manifest: path of ``manifest.json``.
        n_shards, n_frames, n_triplets: totals written.
        tasks_reused: tasks skipped because their shard was already complete.
        skipped_frames, skipped_triplets: counts (reasons are in the manifest).
        seconds: wall time; frames_per_second: decoded frames per wall second.
        timings: seconds per stage summed over tasks.
    """

    out: str
    manifest: str
    n_shards: int
    n_frames: int
    n_triplets: int
    tasks_reused: int
    skipped_frames: int
    skipped_triplets: int
    seconds: float
    frames_per_second: float
    timings: dict[str, float]


def build(config: PipelineConfig | str | Path, root: str | Path | None = None,
          out: str | Path = "shards", *, masks: str | Path | None = None, workers: int = 1,
          executor: cf.Executor | None = None, max_sequences: int | None = None,
          progress: bool = False, warn: Callable[[str], None] | None = None,
          overwrite: bool = False, retries: int = 0, hash_inputs: bool = False) -> BuildReport:
    """Build the shards of a split.

    A rerun into the same folder reuses a finished shard only when its task's identity (see
    :mod:`kitti_prep.build.identity`: split root, input files, masks file, config, schema version)
    is unchanged, rebuilds the others, and removes shards the new plan no longer has; so the folder
    ends up as a fresh build of the current inputs would make it.

    Args:
        config: a :class:`PipelineConfig`, a split name (``"flow2015"``) or a TOML path.
        root: the split's root folder (see data/README.md); default ``$KITTI_ROOT/<subdir>``.
        out: output folder for ``shard-*.h5`` and ``manifest.json``.
        masks: COCO JSON with instance masks (file names relative to ``root``), or None.
        workers: processes for the local pool (1 = in this process).
        executor: any ``concurrent.futures.Executor`` to run tasks on instead (e.g. Dask's).
        max_sequences: use only the first N sequences (N >= 1; quick looks).
        progress: show a tqdm bar (frames, frames/s) on stderr.
        warn: called with one line per skipped frame or problem (default: ignore).
        overwrite: delete an earlier build of another configuration in ``out`` first.
        retries: how often a failed task is tried again (a crashed worker, say).
        hash_inputs: identify input files by their content sha256 (every file is read once
            more) instead of their size and modification time.

    Returns:
        A :class:`BuildReport`.

    Raises:
        DataLayoutError: the tree lacks files (all are named), or the build made no triplet
            (the reasons are named); ConfigError: bad pipeline or option, ``out`` holds a
            build of another configuration (what changed is named), or a spawned worker
            (macOS, Windows) imports a script that calls ``build`` outside
            ``if __name__ == "__main__":``; OutputLockedError: another
            build holds ``out``; ShardError: ``out`` is a file, full, read-only or forbidden.
    """
    from kitti_prep.build.executors import check_not_reentered
    from kitti_prep.build.output_folder import OutputLock, check_output_path, output_error

    check_not_reentered("build()")
    t0 = time.perf_counter()
    config = config if isinstance(config, PipelineConfig) else load_pipeline(config)
    check_pipeline(config)  # also a config changed in Python since it was loaded
    _check_options(workers, max_sequences)
    root = Path(root) if root is not None else default_root(config.reader)
    if not root.is_dir():
        raise DataLayoutError(f"split root {root} does not exist or is not a folder")
    masks_sha256 = _check_masks(masks)
    out = Path(out)
    check_output_path(out)
    _check_out_outside_root(out, root)
    specs = _sequences(config, root, max_sequences, masks, warn)
    try:
        out.mkdir(parents=True, exist_ok=True)
        with OutputLock(out):
            tasks = _tasks(config, specs, root, out, masks, masks_sha256, overwrite, hash_inputs)
            results = _run(tasks, workers, executor, retries, progress, warn)
            manifest, manifest_path = _write_manifest(config, specs, root, out, results,
                                                      masks_sha256, hash_inputs, t0)
    except OSError as exc:  # a full, read-only or forbidden output folder: one clear line
        error = output_error(out, exc)
        if error is None:
            raise
        raise error from None
    if manifest.n_triplets == 0:
        raise DataLayoutError(_no_triplets_reason(manifest, root, out))
    return _report(out, manifest, manifest_path, results, time.perf_counter() - t0)


def _check_options(workers: int, max_sequences: int | None) -> None:
    """ConfigError for a bad ``workers`` or ``max_sequences``."""
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    if max_sequences is not None and (isinstance(max_sequences, bool)
                                      or not isinstance(max_sequences, int) or max_sequences < 1):
        raise ConfigError(f"--max-sequences must be an integer >= 1, got {max_sequences!r}")


def _check_out_outside_root(out: Path, root: Path) -> None:
    """ConfigError when ``out`` is the split root or inside it: the readers scan the root, so
    a later build would take the output folder for (incomplete) input."""
    out_real, root_real = out.resolve(), root.resolve()
    if out_real == root_real or root_real in out_real.parents:
        raise ConfigError(f"--out {out} is inside the split root {root}; a build's output must "
                          "never be where the readers look for input: choose a folder outside "
                          "the root")


def _check_masks(masks: str | Path | None) -> str | None:
    """The sha256 of the masks file, or None without one (DataLayoutError: not a file)."""
    if masks is None:
        return None
    from kitti_prep.shards.files import sha256_file

    if Path(masks).is_dir():
        raise DataLayoutError(f"--masks {masks} is a folder; pass the COCO JSON file of "
                              "instance masks (e.g. written by kitti-prep segment)")
    if not Path(masks).exists():
        raise DataLayoutError(f"mask file {masks} does not exist")
    if not Path(masks).is_file():
        raise DataLayoutError(f"--masks {masks} is {_file_kind(Path(masks))}, not a regular file; "
                              "pass the COCO JSON file of instance masks (e.g. written by "
                              "kitti-prep segment)")
    return sha256_file(masks)


def _file_kind(path: Path) -> str:
    """What ``path`` is when it is neither a regular file nor a folder, in words."""
    import stat

    mode = path.stat().st_mode
    kinds = ((stat.S_ISFIFO, "a named pipe (FIFO)"), (stat.S_ISCHR, "a character device"),
             (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))
    return next((name for test, name in kinds if test(mode)), "a special file")


def _sequences(config: PipelineConfig, root: Path, max_sequences: int | None,
               masks: str | Path | None, warn: Callable[[str], None] | None) -> list[SequenceSpec]:
    """The sequences to build, after the preflight and the checks of poses and masks."""
    specs = list_sequences(config, root)
    if max_sequences is not None:
        specs = specs[:max_sequences]
    if not specs:
        raise DataLayoutError(f"no sequences found under {root} for split {config.name}")
    check_gt_poses(config, specs)
    if warn is not None:
        from kitti_prep.build.split_facts import split_warnings

        for line in split_warnings(config, root):
            warn(line)
    if masks is not None:
        from kitti_prep.instances.coco import check_masks_file

        check_masks_file(masks, root, config.stage("instances") or {}, warn)
    return specs


def _tasks(config: PipelineConfig, specs: list[SequenceSpec], root: Path, out: Path,
           masks: str | Path | None, masks_sha256: str | None, overwrite: bool,
           hash_inputs: bool) -> list:
    """Check the output folder against an earlier build, clear what the plan no longer has,
    and return the build's :class:`~kitti_prep.build.tasks.BuildTask` list."""
    from kitti_prep.build.output_folder import check_previous, created_stamp, remove_stale
    from kitti_prep.build.tasks import BuildTask

    config_hash = config.hash()
    check_previous(out, config_hash, overwrite, config.to_dict())
    created = created_stamp(out, config_hash)
    parts = plan_tasks(specs, config.shards["frames_per_shard"])
    remove_stale(out, len(parts))
    return [BuildTask(index=i, parts=p, config=config.to_dict(), config_hash=config_hash,
                      out=str(out), root=str(root), masks=str(masks) if masks else None,
                      created=created, masks_sha256=masks_sha256, content_hashes=hash_inputs)
            for i, p in enumerate(parts)]


def _run(tasks: list, workers: int, executor: cf.Executor | None, retries: int, progress: bool,
         warn: Callable[[str], None] | None) -> list:
    """Run the tasks (:func:`kitti_prep.build.executors.run_tasks`) with the output-folder
    hooks."""
    from kitti_prep.build import tasks as task_module
    from kitti_prep.build.executors import run_tasks
    from kitti_prep.build.output_folder import check_task_space, remove_temporaries

    def warn_skips(result: Any) -> None:  # a remote task could not call warn itself
        if warn and not result.reused:
            for item in result.partial["skipped"]["frames"]:
                warn(f"skipped frame {item['key']}: {item['reason']}")

    return run_tasks(tasks, task_module.run_task, workers=workers, executor=executor,
                     retries=retries, progress=progress, warn=warn, admit=check_task_space,
                     discard=remove_temporaries, on_remote_result=warn_skips)


def _write_manifest(config: PipelineConfig, specs: list[SequenceSpec], root: Path, out: Path,
                    results: list, masks_sha256: str | None, hash_inputs: bool,
                    t0: float) -> tuple[Any, Path]:
    """Merge the tasks' partial manifests with the split's facts into ``manifest.json``; write
    ``timings.json``. Returns the manifest and its path."""
    from kitti_prep.build.identity import identity_digest
    from kitti_prep.build.output_folder import write_timings
    from kitti_prep.shards import Manifest, folder_egomotion_quality, merge
    from kitti_prep.build.split_facts import split_counts, split_info
    from kitti_prep.build.subsets import assign_subset

    partials = [Manifest.from_dict(r.partial, where=f"task {r.index}") for r in results]
    files = [e.file for p in partials for e in p.shards]
    manifest = merge(partials, quality=folder_egomotion_quality(out, files))
    manifest.assignment = {
        s.group: assign_subset(s.group, config.assign["val_fraction"], config.assign["seed"])
        for s in specs}
    manifest.groups = {s.sequence: s.group for s in specs if s.group != s.sequence}
    info = split_info(config, root)
    manifest.info.update(info)
    manifest.info["counts"] = split_counts(config, specs, info)
    manifest.identity = {
        "root": str(root.resolve()), "masks_sha256": masks_sha256,
        "content_hashes": bool(hash_inputs),
        "tasks": {p.shards[0].file: identity_digest(
            {k: v for k, v in p.identity.items() if k != "config"}) for p in partials}}
    manifest_path = manifest.write(out / "manifest.json", timings=False)
    write_timings(out, manifest.timings, time.perf_counter() - t0)
    return manifest, manifest_path


def _report(out: Path, manifest: Any, manifest_path: Path, results: list,
            seconds: float) -> BuildReport:
    decoded = sum(r.frames_decoded for r in results if not r.reused)
    return BuildReport(
        out=str(out), manifest=str(manifest_path), n_shards=len(results),
        n_frames=manifest.n_frames, n_triplets=manifest.n_triplets,
        tasks_reused=sum(r.reused for r in results),
        skipped_frames=len(manifest.skipped_frames),
        skipped_triplets=len(manifest.skipped_triplets),
        seconds=seconds, frames_per_second=decoded / seconds if seconds > 0 else 0.0,
        timings=dict(manifest.timings))


def _no_triplets_reason(manifest: Any, root: Path, out: Path) -> str:
    """The one-line error of a build that wrote no triplet, with the first skip reason."""
    records = manifest.skipped_frames or manifest.skipped_triplets
    if not records:
        return (f"the build wrote 0 triplets: the sequences under {root} have no three "
                "consecutive frames")
    what = "frame(s)" if manifest.skipped_frames else "triplet(s)"
    first = min(records, key=lambda r: str(r.get("key", "")))
    return (f"the build wrote 0 triplets: {len(records)} {what} skipped, the first "
            f"{first.get('key')}: {first.get('reason')} (all in 'skipped' of "
            f"{out / 'manifest.json'})")
