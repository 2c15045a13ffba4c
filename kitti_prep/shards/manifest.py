"""The ``manifest.json`` of a shard folder: what was built, from what, and what was skipped.

Layout (keys sorted, lists in a stable order, so identical builds give identical bytes; only
``timings`` holds wall-clock figures, leave it empty with ``to_json(timings=False)`` where byte
identity matters)::

    {
      "schema_version": 1,
      "split": "flow2015",
      "config_hash": "<sha256 of the resolved pipeline config>",
      "egomotion": {"source": "gt", "quality": {"n": 400, "vo_ok_rate": 1.0, ...}},
      "shards": [{"file": "shard-00000.h5", "frames": 5, "triplets": 3,
                  "sha256": "...", "sequences": ["000000"]}, ...],
      "assignment": {"<group>": "train" | "val", ...},
      "groups": {"<sequence>": "<group>", ...},       # omitted sequences are their own group
      "skipped": {"frames": [{"key": ..., "reason": ...}], "triplets": [...]},
      "timings": {"<stage>": seconds, ...},
      "info": {...},                                   # free-form: instance drops, leakage, ...
      "identity": {...}                                # what the shards were built from
    }

``identity`` (see :mod:`kitti_prep.build.identity`): in a task's partial manifest the full identity
of its task plus the resolved config (``"config"``); in ``manifest.json`` the resolved split root,
the masks file's sha256, whether inputs were content-hashed, and ``"tasks"``: shard file ->
digest of its task identity.

Worker processes each write a partial manifest (``write`` to any path); the main process combines
them with :func:`merge` and writes ``manifest.json``.
"""

from __future__ import annotations

import json
import math
import os
import secrets
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Iterable

from kitti_prep import SCHEMA_VERSION
from kitti_prep.errors import ShardError
from kitti_prep.shards.schema import check_schema_version

SUBSET_NAMES = ("train", "val")


@dataclass(frozen=True)
class ShardEntry:
    """One shard in the manifest.

    Attributes:
        file: file name inside the folder.
        frames: rows of ``frames/``.
        triplets: rows of ``triplets/``.
        sha256: hex digest of the file.
        sequences: sorted sequence ids in the shard.
    """

    file: str
    frames: int
    triplets: int
    sha256: str
    sequences: tuple[str, ...] = ()

    @classmethod
    def from_info(cls, info) -> "ShardEntry":
        """Build the entry of a :class:`~kitti_prep.shards.writer.ShardInfo`."""
        return cls(info.file, info.n_frames, info.n_triplets, info.sha256, tuple(info.sequences))

    def to_dict(self) -> dict:
        return {
            "file": self.file,
            "frames": self.frames,
            "triplets": self.triplets,
            "sha256": self.sha256,
            "sequences": sorted(self.sequences),
        }


@dataclass
class Manifest:
    """Contents of ``manifest.json`` (see the module docstring for the JSON layout).

    Attributes:
        split: the named pipeline (``flow2015``, ``raw``, ...).
        config_hash: hash of the resolved pipeline config.
        shards: the shards, sorted by file name on write.
        assignment: train/val per group (drive or sequence), never per frame.
        groups: sequence -> group where they differ (a missing sequence is its own group).
        skipped_frames, skipped_triplets: ``{"key": ..., "reason": ...}`` records.
        timings: seconds per stage.
        egomotion_source: ``"gt"``, ``"vo"`` or ``"none"``.
        egomotion_quality: summary such as ``{"n": ..., "vo_ok_rate": ..., "inliers_median": ...,
            "rmse_median": ...}`` (see :func:`egomotion_quality`).
        info: free-form report data (e.g. ``{"instances": {"small": 12, ...}}``).
        schema_version: shard schema version.
        identity: what the shards were built from (see the module docstring); {} when unknown.
    """

    split: str
    config_hash: str = ""
    shards: list[ShardEntry] = field(default_factory=list)
    assignment: dict[str, str] = field(default_factory=dict)
    groups: dict[str, str] = field(default_factory=dict)
    skipped_frames: list[dict] = field(default_factory=list)
    skipped_triplets: list[dict] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    egomotion_source: str = "none"
    egomotion_quality: dict[str, Any] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)
    schema_version: int = SCHEMA_VERSION
    identity: dict[str, Any] = field(default_factory=dict)

    # -- queries ---------------------------------------------------------------------------

    def group_of(self, sequence: str) -> str:
        """The train/val group of a sequence (itself unless ``groups`` says otherwise)."""
        return self.groups.get(sequence, sequence)

    def subset_of(self, sequence: str) -> str | None:
        """``"train"``, ``"val"`` or None (not assigned) for a sequence."""
        return self.assignment.get(self.group_of(sequence))

    @property
    def n_triplets(self) -> int:
        return sum(s.triplets for s in self.shards)

    @property
    def n_frames(self) -> int:
        return sum(s.frames for s in self.shards)

    # -- (de)serialisation -----------------------------------------------------------------

    def to_dict(self, timings: bool = True) -> dict:
        """The JSON object, with every list in a stable order."""
        for group, subset in self.assignment.items():
            if subset not in SUBSET_NAMES:
                raise ShardError(f"manifest assigns group {group!r} to {subset!r}; use 'train' or 'val'")

        def skipped(records: list[dict]) -> list[dict]:
            return sorted(records, key=lambda r: (str(r.get("key", "")), str(r.get("reason", ""))))

        out = {
            "schema_version": self.schema_version,
            "split": self.split,
            "config_hash": self.config_hash,
            "egomotion": {"source": self.egomotion_source, "quality": self.egomotion_quality},
            "shards": [s.to_dict() for s in sorted(self.shards, key=lambda s: s.file)],
            "assignment": dict(self.assignment),
            "groups": dict(self.groups),
            "skipped": {"frames": skipped(self.skipped_frames), "triplets": skipped(self.skipped_triplets)},
            "timings": dict(self.timings) if timings else {},
            "info": self.info,
        }
        if self.identity:
            out["identity"] = self.identity
        return out

    def to_json(self, timings: bool = True) -> str:
        """Deterministic JSON text (sorted keys, 2-space indent, trailing newline).

        NaN/inf in the quality summary are written as null (strict JSON).
        """
        return json.dumps(_finite(self.to_dict(timings)), sort_keys=True, indent=2, allow_nan=False) + "\n"

    @classmethod
    def from_dict(cls, data: dict, where: str = "manifest") -> "Manifest":
        """Parse the JSON object; raises ShardError on a wrong schema version or layout."""
        if not isinstance(data, dict):
            raise ShardError(f"{where} is not a JSON object")
        check_schema_version(data.get("schema_version"), where)
        try:
            ego = data.get("egomotion", {})
            skipped = data.get("skipped", {})
            shards = [
                ShardEntry(
                    file=str(s["file"]),
                    frames=int(s["frames"]),
                    triplets=int(s["triplets"]),
                    sha256=str(s["sha256"]),
                    sequences=tuple(s.get("sequences", ())),
                )
                for s in data["shards"]
            ]
            return cls(
                split=str(data["split"]),
                config_hash=str(data.get("config_hash", "")),
                shards=shards,
                assignment=dict(data.get("assignment", {})),
                groups=dict(data.get("groups", {})),
                skipped_frames=list(skipped.get("frames", [])),
                skipped_triplets=list(skipped.get("triplets", [])),
                timings=dict(data.get("timings", {})),
                egomotion_source=str(ego.get("source", "none")),
                egomotion_quality=dict(ego.get("quality", {})),
                info=dict(data.get("info", {})),
                schema_version=int(data["schema_version"]),
                identity=dict(data.get("identity") or {}),
            )
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise ShardError(f"{where} is malformed ({type(exc).__name__}: {exc}); rebuild the folder") from exc

    def write(self, path: str | os.PathLike, timings: bool = True) -> Path:
        """Write atomically: ``<path>.<pid>-<hex>.tmp``, fsync, ``os.replace``. Returns the path."""
        path = Path(path)
        tmp = path.with_name(f"{path.name}.{os.getpid()}-{secrets.token_hex(4)}.tmp")
        text = self.to_json(timings)
        try:
            with open(tmp, "w", encoding="utf-8") as fh:
                fh.write(text)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, path)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        return path

    @classmethod
    def read(cls, path: str | os.PathLike) -> "Manifest":
        """Read a manifest file (or ``<folder>/manifest.json`` when given a folder).

        Raises:
            ShardError: missing, not JSON, wrong schema version or malformed.
        """
        path = Path(path)
        if path.is_dir():
            path = path / "manifest.json"
        elif not path.exists() and path.suffix != ".json":
            raise ShardError(f"shard folder {path} does not exist")
        if path.name == "manifest.json" and not path.parent.is_dir():
            raise _not_a_folder(path.parent)
        if not path.is_file():
            raise ShardError(
                f"no manifest at {path}; this is not a finished kitti-prep shard folder "
                "(build it with `kitti-prep build`, or rerun an interrupted build)"
            )
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ShardError(f"manifest {path} is not valid JSON ({exc}); rebuild the folder") from exc
        return cls.from_dict(data, where=f"manifest {path}")


def _not_a_folder(folder: Path) -> ShardError:
    """The error for a shard folder that is missing or is something else (a file, say)."""
    if folder.exists():
        return ShardError(f"shard folder {folder} is a file, not a folder; give the build's "
                          "output folder (the one holding manifest.json)")
    return ShardError(f"shard folder {folder} does not exist")


def _finite(obj):
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def _merge_info(a: Any, b: Any, where: str) -> Any:
    """Numbers add, lists concatenate, dicts merge per key, equal values stay."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = dict(a)
        for k, v in b.items():
            out[k] = _merge_info(out[k], v, f"{where}.{k}") if k in out else v
        return out
    if isinstance(a, bool) or isinstance(b, bool):
        if a == b:
            return a
    elif isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return a + b
    if isinstance(a, list) and isinstance(b, list):
        return a + b
    if a == b:
        return a
    raise ShardError(f"partial manifests disagree on {where}: {a!r} vs {b!r}")


def merge(partials: Iterable[Manifest], quality: dict | None = None) -> Manifest:
    """Combine the partial manifests of one build's tasks into one.

    Partials are taken in the order of their first shard file, so the result does not depend on
    the order the tasks finished in. Shards and skipped records are concatenated, assignments and groups united, timings summed
    per stage, ``info`` merged (numbers add, lists concatenate, dicts per key). The ego-motion
    quality of the result is ``quality`` when given (compute it exactly with
    :func:`egomotion_quality` over the finished folder); otherwise the partials' figures are
    combined: counts add, rates and medians are averaged weighted by ``n`` (an approximation
    for the medians).

    Args:
        partials: manifests of one build (same split, config hash, schema, ego-motion source).
        quality: exact quality summary for the result, or None.

    Returns:
        The merged :class:`Manifest`.

    Raises:
        ShardError: no partials, partials of different builds, a shard file listed twice, or a
            group assigned to both train and val.
    """
    parts = list(partials)
    if not parts:
        raise ShardError("merge needs at least one partial manifest")
    # a fixed order (by first shard file) makes the result independent of task completion order
    parts.sort(key=lambda p: (min((s.file for s in p.shards), default=""), p.to_json(timings=False)))
    first = parts[0]
    for p in parts[1:]:
        for attr in ("schema_version", "split", "config_hash", "egomotion_source"):
            if getattr(p, attr) != getattr(first, attr):
                raise ShardError(
                    f"partial manifests come from different builds: {attr} "
                    f"{getattr(first, attr)!r} vs {getattr(p, attr)!r}"
                )
    out = replace(first, shards=[], assignment={}, groups={}, skipped_frames=[], skipped_triplets=[],
                  timings={}, info={}, egomotion_quality={}, identity={})
    seen: set[str] = set()
    for p in parts:
        for s in p.shards:
            if s.file in seen:
                raise ShardError(f"shard {s.file} is listed by two partial manifests")
            seen.add(s.file)
            out.shards.append(s)
        for name, mapping in (("assignment", out.assignment), ("groups", out.groups)):
            for k, v in getattr(p, name).items():
                if mapping.get(k, v) != v:
                    raise ShardError(f"partial manifests put {k!r} in {mapping[k]!r} and {v!r} ({name})")
                mapping[k] = v
        out.skipped_frames.extend(p.skipped_frames)
        out.skipped_triplets.extend(p.skipped_triplets)
        for stage, sec in p.timings.items():
            out.timings[stage] = out.timings.get(stage, 0.0) + float(sec)
        out.info = _merge_info(out.info, p.info, "info")
    out.shards.sort(key=lambda s: s.file)
    out.egomotion_quality = quality if quality is not None else _merge_quality(
        [p.egomotion_quality for p in parts]
    )
    return out


def _merge_quality(parts: list[dict]) -> dict:
    parts = [q for q in parts if q and q.get("n")]
    if not parts:
        return {}
    n = sum(q["n"] for q in parts)
    out: dict[str, Any] = {"n": n}
    for k in sorted({k for q in parts for k in q} - {"n"}):
        vals = [(q["n"], q[k]) for q in parts if isinstance(q.get(k), (int, float)) and q[k] is not None]
        vals = [(w, v) for w, v in vals if math.isfinite(v)]
        if vals:
            out[k] = sum(w * v for w, v in vals) / sum(w for w, _ in vals)
    return out


def egomotion_quality(vo_inliers, vo_rmse, vo_ok) -> dict:
    """Summary of ego-motion quality over directions (two per triplet).

    Args:
        vo_inliers: inlier counts, any shape, int (-1 = not from VO, left out of the median).
        vo_rmse: reprojection RMSE, px, same shape (NaN = unknown, left out).
        vo_ok: trust flags, same shape, bool.

    Returns:
        ``{"n", "vo_ok_rate", "inliers_median", "rmse_median"}``; medians are None without data.
    """
    import numpy as np

    inl = np.asarray(vo_inliers).ravel()
    rmse = np.asarray(vo_rmse, np.float64).ravel()
    ok = np.asarray(vo_ok, bool).ravel()
    n = int(ok.size)
    inl = inl[inl >= 0]
    rmse = rmse[np.isfinite(rmse)]
    return {
        "n": n,
        "vo_ok_rate": float(ok.mean()) if n else None,
        "inliers_median": float(np.median(inl)) if inl.size else None,
        "rmse_median": float(np.median(rmse)) if rmse.size else None,
    }


def format_counts(c: dict) -> str:
    """Render a counts record as lines of text.

    Args:
        c: the dict of :func:`kitti_prep.build.counts.plan_counts` (``kitti-prep plan``), as a
            manifest stores it in ``info.counts``: ``excluded``, ``sequences_read``,
            ``frames_read``, ``lost_at_ends``, ``lost_at_gaps``, ``triplets``, ``train``,
            ``val``, ``assign`` (and optionally ``source``).

    Returns:
        The lines, joined by newlines (no trailing newline).
    """
    ex = c["excluded"]
    lines = ["how the counts arise" + (f" (from {c['source']})" if c.get("source") else "")]
    if ex["sequences"]:
        lines.append(f"  excluded             {ex['sequences']} sequences, {ex['frames']} frames: "
                     f"{ex['reason']}")
    lines += [
        f"  read                 {c['sequences_read']} sequences, {c['frames_read']} frames",
        f"  lost at ends         {c['lost_at_ends']} frames (first and last of each sequence)",
        f"  lost at gaps         {c['lost_at_gaps']} frames (next to a missing frame number)",
        f"  triplets             {c['triplets']}",
    ]
    a = c["assign"]
    for name in ("train", "val"):
        s = c[name]
        lines.append(f"    {name:<5}              {s['triplets']} triplets, {s['groups']} groups "
                     f"({s['sequences']} sequences)")
    lines.append(f"  train/val            by group, val_fraction {a['val_fraction']}, "
                 f"seed {a['seed']}")
    return "\n".join(lines)
