"""How a build's sample counts arise, from frame numbers alone (no image is read).

A split's triplets are its frames t whose neighbours t-1 and t+1 exist in the same sequence
(and, where the split restricts them, whose t is an allowed centre). Counted per sequence from
its frame numbers:

* frames read: the sequences kept after the split's exclusions (``raw``: the 29 scene flow 2015
  drives; ``flow2015_multiview``: the subsets not read);
* centres lost to sequence ends: the first and last frame of each sequence;
* centres lost to gaps: other frames next to a missing frame number;
* train / val: whole sequence groups (drives, scenes), by the pipeline's ``[assign]`` hash.

:func:`plan_counts` does it for a mapping of sequence names to frame numbers;
:func:`read_drive_lengths` reads such a mapping from a file (``kitti-prep plan --drive-lengths``);
:func:`counts_from_specs` for a build's listed sequences (``manifest.json`` ``info.counts``).
They are rendered as text by :func:`kitti_prep.shards.manifest.format_counts`, where the
manifest's readers find it too.
A build can lose more than planned: frames that fail to decode (``skipped`` in the manifest).
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable, Mapping
from pathlib import Path

from kitti_prep.errors import CorruptFileError, DataLayoutError

__all__ = ["counts_from_specs", "plan_counts", "plan_from_file", "read_drive_lengths"]

_DATE_DRIVE = re.compile(r"(?:(?P<date>\d{4}_\d{2}_\d{2})/)?(?P<name>[\w.-]+)")


def _sequence_name(text: str, path: Path, n: int) -> str:
    m = _DATE_DRIVE.fullmatch(text)
    if m is None:
        raise CorruptFileError(f"drive lengths file {path} line {n}: {text!r} is not a drive or "
                               "sequence name")
    name = m.group("name")
    if re.fullmatch(r"\d{4}_\d{2}_\d{2}_drive_\d{4}", name):
        name += "_sync"
    return name


def read_drive_lengths(path: str | os.PathLike) -> dict[str, list[int]]:
    """Read the frame numbers of each sequence from a text file.

    Two line formats (one per file; blank lines and ``#`` comments skipped):

    * ``<sequence> <frames>``: a sequence with frames 0 .. frames-1, e.g.
      ``2011_09_26_drive_0001_sync 108`` (``_sync`` and a ``<date>/`` prefix optional) or
      ``testing_000000 21`` (a multi-view scene);
    * one frame per line, as public split files name raw frames: ``<date>/<drive> <frame>
      l|r`` (monodepth2), ``<date> <drive> <frame>`` (SfMLearner, train_mapping.txt) or
      ``<drive> <10-digit frame>`` (self-mono-sf's ``kitti_raw_all_imgs.txt``); a frame
      named twice (both cameras) counts once. Such a file counts only the frames it names: a
      split file that leaves frames out gives fewer frames than the drive has.

    Returns:
        ``{sequence: sorted frame numbers}`` in first-seen order.

    Raises:
        DataLayoutError: the file does not exist.
        CorruptFileError: a line fits neither format, the file mixes them, or it lists nothing
            (file and line named).
    """
    from kitti_prep.io._text import read_text_lines

    path = Path(path)
    frames: dict[str, set[int]] = {}
    kind = None
    for n, line in enumerate(read_text_lines(path, "drive lengths file"), start=1):
        parts = line.split("#", 1)[0].split()
        if not parts:
            continue
        if len(parts) == 2 and re.fullmatch(r"\d{10}", parts[1]):
            this, name, numbers = "frames", _sequence_name(parts[0], path, n), [int(parts[1])]
        elif len(parts) == 2 and parts[1].isdigit():
            this, name, numbers = "lengths", _sequence_name(parts[0], path, n), range(int(parts[1]))
        elif len(parts) == 3 and "/" in parts[0] and parts[1].isdigit() and parts[2] in ("l", "r"):
            this, name, numbers = "frames", _sequence_name(parts[0], path, n), [int(parts[1])]
        elif len(parts) == 3 and parts[2].isdigit() and re.fullmatch(r"\d{4}_\d{2}_\d{2}",
                                                                         parts[0]):
            this, name, numbers = "frames", _sequence_name(parts[1], path, n), [int(parts[2])]
        else:
            raise CorruptFileError(
                f"drive lengths file {path} line {n} reads {line.strip()!r}; expected "
                "'<drive> <frames>' or one frame per line ('<date>/<drive> <frame> l|r', "
                "'<date> <drive> <frame>' or '<drive> <10-digit frame>')")
        if kind is not None and this != kind:
            raise CorruptFileError(f"drive lengths file {path} line {n} mixes '<drive> <frames>' "
                                   "lines with one-frame-per-line lines")
        kind = this
        frames.setdefault(name, set()).update(numbers)
    if not frames:
        raise CorruptFileError(f"drive lengths file {path} lists no sequence")
    return {name: sorted(v) for name, v in frames.items()}


def _centres(frames: Iterable[int], allowed: Iterable[int] | None,
             lone: bool = False) -> tuple[int, int, int]:
    """(triplets, centres lost to the sequence ends, centres lost to gaps); with ``lone``
    (``SequenceSpec.lone_centres``) every allowed centre present is a triplet."""
    present = sorted(set(frames))
    if not present:
        return 0, 0, 0
    have = set(present)
    if lone and allowed is not None:
        return len(set(allowed) & have), 0, 0
    ok = {t for t in present if t - 1 in have and t + 1 in have}
    if allowed is not None:
        allowed = set(allowed)
        lost = {t for t in allowed & have if t not in ok}
        ends = {t for t in lost if t in (present[0], present[-1])}
        return len(ok & allowed), len(ends), len(lost - ends)
    ends = {present[0], present[-1]} - ok
    return len(ok), len(ends), len(present) - len(ok) - len(ends)


def plan_counts(sequences: Mapping[str, Iterable[int]], *, val_fraction: float, seed: int,
                groups: Mapping[str, str] | None = None,
                centres: Mapping[str, Iterable[int] | None] | None = None,
                excluded: Mapping[str, int] | None = None, split: str = "",
                exclusion: str = "", lone: Iterable[str] = ()) -> dict:
    """Count the triplets a build of these sequences makes, and where frames are lost.

    Args:
        sequences: ``{sequence: frame numbers}`` of the sequences read.
        val_fraction, seed: the pipeline's ``[assign]`` (train/val by group, stable hash).
        groups: ``{sequence: group}`` where the group is not the sequence itself.
        centres: ``{sequence: allowed centre frames}`` where a split restricts them.
        excluded: ``{sequence: frames}`` left out by the split, for the report.
        split, exclusion: the split name and why ``excluded`` were left out, for the report.
        lone: sequences whose centres form triplets without their neighbours (``eigen_test``).

    Returns:
        A JSON-ready dict: ``split``, ``sequences_read``, ``frames_read``, ``excluded``
        (``{"reason", "sequences", "frames"}``), ``lost_at_ends``, ``lost_at_gaps``,
        ``triplets``, ``train`` / ``val`` (``{"groups", "sequences", "triplets"}``),
        ``assign`` (val_fraction, seed).
    """
    from kitti_prep.build.subsets import assign_subset

    groups = groups or {}
    centres = centres or {}
    lone = set(lone)
    excluded = dict(excluded or {})
    subsets = {k: {"groups": set(), "sequences": 0, "triplets": 0} for k in ("train", "val")}
    frames_read = ends = gaps = triplets = 0
    for name, numbers in sequences.items():
        numbers = list(numbers)
        n, e, g = _centres(numbers, centres.get(name), name in lone)
        frames_read += len(set(numbers))
        ends, gaps, triplets = ends + e, gaps + g, triplets + n
        group = groups.get(name, name)
        sub = subsets[assign_subset(group, val_fraction, seed)]
        sub["groups"].add(group)
        sub["sequences"] += 1
        sub["triplets"] += n
    return {
        "split": split,
        "sequences_read": len(sequences),
        "frames_read": frames_read,
        "excluded": {"reason": exclusion, "sequences": len(excluded),
                     "frames": sum(excluded.values())},
        "lost_at_ends": ends,
        "lost_at_gaps": gaps,
        "triplets": triplets,
        **{k: {"groups": len(v["groups"]), "sequences": v["sequences"],
               "triplets": v["triplets"]} for k, v in subsets.items()},
        "assign": {"val_fraction": val_fraction, "seed": seed},
    }


def _exclusions(config, names: Iterable[str]) -> tuple[set[str], str]:
    """The sequences that ``config``'s reader leaves out, and why."""
    opts = config.reader_options
    if config.reader == "raw" and opts.get("exclude_flow2015", True):
        from kitti_prep.io.raw import FLOW2015_DRIVES

        flow = {d + "_sync" for d in FLOW2015_DRIVES}
        return {n for n in names if n in flow}, "scene flow 2015 drives (train_mapping.txt)"
    if config.reader == "flow2015_multiview":
        subsets = tuple(opts.get("subsets", ("testing",)))
        return ({n for n in names if n.split("_", 1)[0] not in subsets},
                f"subsets not read (reader option subsets = {list(subsets)})")
    if config.reader == "eigen_test":
        from kitti_prep.io.eigen_test import listed_frames

        listed = listed_frames(opts.get("split_file", "eigen"))
        return {n for n in names if n not in listed}, "drives without a listed frame"
    return set(), ""


def plan_from_file(config, path: str | os.PathLike) -> dict:
    """:func:`plan_counts` for a pipeline and a drive-lengths file (see
    :func:`read_drive_lengths`), with the reader's exclusions applied.

    Raises:
        DataLayoutError, CorruptFileError: as :func:`read_drive_lengths`; DataLayoutError too
            when every listed sequence is excluded.
    """
    lengths = read_drive_lengths(path)
    out, why = _exclusions(config, lengths)
    kept = {n: v for n, v in lengths.items() if n not in out}
    if not kept:
        raise DataLayoutError(f"drive lengths file {path}: every listed sequence ({len(lengths)}) "
                              f"is excluded by split {config.name} ({why})")
    centres, lone = None, ()
    if config.reader == "eigen_test":  # only the listed frames and their neighbours are read
        from kitti_prep.io.eigen_test import listed_frames

        listed = listed_frames(config.reader_options.get("split_file", "eigen"))
        centres = {n: listed[n][1] for n in kept}
        kept = {n: [i for i in v if {i - 1, i, i + 1} & set(centres[n])] for n, v in kept.items()}
        lone = list(kept)
    result = plan_counts(kept, val_fraction=config.assign["val_fraction"],
                         seed=config.assign["seed"], excluded={n: len(lengths[n]) for n in out},
                         split=config.name, exclusion=why, centres=centres, lone=lone)
    result["source"] = str(path)
    return result


def counts_from_specs(config, specs, excluded: Mapping[str, int] | None = None,
                      exclusion: str = "") -> dict:
    """:func:`plan_counts` for a build's listed sequences (``SequenceSpec`` list)."""
    return plan_counts({s.sequence: [f.index for f in s.frames] for s in specs},
                       val_fraction=config.assign["val_fraction"], seed=config.assign["seed"],
                       groups={s.sequence: s.group for s in specs},
                       centres={s.sequence: s.triplet_centres for s in specs},
                       excluded=excluded, split=config.name, exclusion=exclusion,
                       lone=[s.sequence for s in specs if s.lone_centres])
