"""The identity of a build task: everything that shapes the shard it writes.

A finished shard is reused on a rerun only when its task's identity is unchanged. The identity
holds the package's schema version, the resolved pipeline config (and its hash), the resolved
split root, the sha256 of the masks file (or None), the task's frames (sequence, calibration,
timestamps, poses, centres allowed) and its input files (images and ground truth): by name,
size and modification time, or by content sha256 where ``content_hashes`` asks for it. It is
stored in the task's partial manifest, so that a rerun can say what changed.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

from kitti_prep import SCHEMA_VERSION
from kitti_prep.shards.files import sha256_file

IDENTITY_KEYS = ("schema_version", "config_hash", "root", "masks_sha256", "content_hashes",
                 "sequences", "frames_sha256", "files_sha256")
"""Keys of a task identity, in the order a difference is reported."""

_WHAT = {
    "schema_version": "the shard schema version",
    "config_hash": "the pipeline configuration",
    "root": "the split root (--root)",
    "masks_sha256": "the masks file (--masks)",
    "content_hashes": "the input check (--hash-inputs)",
    "sequences": "the sequences and frames of the task (--max-sequences or the input tree)",
    "frames_sha256": "the frames' calibration, timestamps or poses",
    "files_sha256": "the input files (names, sizes, modification times or contents)",
}


def _file_record(path: str, root: Path, content: bool) -> list:
    rel = os.path.relpath(path, root)
    try:
        st = os.stat(path)
    except OSError:
        return [rel, None]
    if content:
        try:
            return [rel, st.st_size, sha256_file(path)]
        except OSError:
            return [rel, None]
    return [rel, st.st_size, st.st_mtime_ns]


def _array(a: Any) -> Any:
    import numpy as np

    return None if a is None else np.asarray(a, np.float64).round(12).tolist()


def task_identity(task: Any, content_hashes: bool = False) -> dict[str, Any]:
    """The identity of a :class:`kitti_prep.build.tasks.BuildTask`.

    Args:
        task: the task (its ``parts``, ``config_hash``, ``root``, ``masks_sha256``).
        content_hashes: identify input files by their content sha256 instead of
            (size, mtime); slower (every file is read) but immune to copied or touched files.

    Returns:
        A JSON-ready dict with the keys of :data:`IDENTITY_KEYS`: ``sequences`` is a list of
        ``[sequence, first frame index, last frame index, number of frames]``; the ``*_sha256``
        entries digest the frames' metadata and the input files; a missing file counts with
        size None.
    """
    root = Path(task.root)
    frames = hashlib.sha256()
    files = hashlib.sha256()
    sequences = []
    for spec, start, end in task.parts:
        chosen = spec.frames[start:end]
        sequences.append([spec.sequence, chosen[0].index if chosen else None,
                          chosen[-1].index if chosen else None, len(chosen)])
        head = [spec.sequence, spec.group, _array(spec.calib.K), float(spec.calib.baseline),
                list(spec.calib.size), spec.grey,
                None if spec.triplet_centres is None else list(spec.triplet_centres)]
        if spec.lone_centres:  # only then, so that other splits keep their identities
            head.append("lone_centres")
        frames.update(json.dumps(head).encode())
        for fs in chosen:
            frames.update(json.dumps([fs.index, fs.timestamp_ns, _array(fs.pose),
                                      fs.rel_path]).encode())
            paths = [fs.left_path, fs.right_path] + [fs.gt_paths[k] for k in sorted(fs.gt_paths)]
            names = ["left", "right"] + sorted(fs.gt_paths)
            for name, path in zip(names, paths):
                files.update(json.dumps([name, _file_record(path, root, content_hashes)]).encode())
    return {
        "schema_version": SCHEMA_VERSION,
        "config_hash": task.config_hash,
        "root": str(root.resolve()),
        "masks_sha256": task.masks_sha256,
        "content_hashes": bool(content_hashes),
        "sequences": sequences,
        "frames_sha256": frames.hexdigest(),
        "files_sha256": files.hexdigest(),
    }


def identity_digest(identity: dict[str, Any]) -> str:
    """sha256 (hex) of an identity's canonical JSON."""
    return hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()


def identity_changes(old: dict[str, Any] | None, new: dict[str, Any]) -> list[str]:
    """What differs between a stored identity and the current one, in words (empty: same).

    Args:
        old: the identity stored with a finished shard (None or {} for a shard without one).
        new: the identity of the task now.
    """
    if not old:
        return ["the shard records no input identity (built by an older kitti-prep)"]
    return [_WHAT[k] for k in IDENTITY_KEYS if old.get(k) != new.get(k)]


def config_changes(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """What differs between two resolved pipeline configs (``PipelineConfig.to_dict()``).

    Returns:
        Short phrases such as ``"stage egomotion: source 'vo' -> 'gt'"`` or
        ``"shards: compression 'none' -> 'gzip'"``; empty when they are equal.
    """
    out = []
    for key in ("name", "reader"):
        if old.get(key) != new.get(key):
            out.append(f"{key} {old.get(key)!r} -> {new.get(key)!r}")
    for key in ("reader_options", "shards", "assign"):
        out += _dict_changes(key, old.get(key) or {}, new.get(key) or {})
    old_stages = [s.get("name") for s in old.get("stages", [])]
    new_stages = [s.get("name") for s in new.get("stages", [])]
    if old_stages != new_stages:
        out.append(f"stages {old_stages} -> {new_stages}")
    else:
        for a, b in zip(old.get("stages", []), new.get("stages", [])):
            out += _dict_changes(f"stage {a.get('name')}", a, b)
    return out


def _dict_changes(where: str, old: dict, new: dict) -> list[str]:
    keys = sorted(set(old) | set(new))
    return [f"{where}: {k} {old.get(k)!r} -> {new.get(k)!r}" for k in keys
            if old.get(k) != new.get(k)]
