"""The value types of a pipeline TOML, checked key by key when it is loaded.

Each check raises one :class:`ConfigError` naming the key, its value and what is allowed, so a
wrong type never reaches the build (where it would fail as a ``TypeError`` after the output
folder was taken). The stages' own parameters and their order are checked in
:mod:`kitti_prep.stages.checks`.
"""

from __future__ import annotations

from typing import Any

from kitti_prep.errors import ConfigError

_IDS = "a sequence id (string or integer) or a list of them"


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _ids(value: Any) -> bool:
    items = value if isinstance(value, list) else [value]
    return all(isinstance(v, str) or _is_int(v) for v in items)


def _subsets(value: Any) -> bool:
    return isinstance(value, list) and all(isinstance(v, str) and v in ("training", "testing")
                                           for v in value)


_KINDS: dict[str, tuple[Any, str]] = {
    "str": (lambda v: isinstance(v, str), "a string"),
    "bool": (lambda v: isinstance(v, bool), "true or false"),
    "count": (lambda v: _is_int(v) and v >= 1, "an integer >= 1"),
    "ids": (_ids, _IDS),
    "subsets": (_subsets, 'a list of "training" and "testing"'),
}

READER_OPTIONS: dict[str, dict[str, str]] = {
    "flow2015": {"sequences": "ids", "max_frames": "count", "max_sequences": "count"},
    "flow2015_multiview": {"subsets": "subsets", "sequences": "ids", "max_frames": "count",
                           "max_sequences": "count"},
    "raw": {"sequences": "ids", "exclude_flow2015": "bool", "max_frames": "count",
            "max_sequences": "count", "poses": "bool"},
    "odometry": {"sequences": "ids", "images": "str", "max_frames": "count",
                 "max_sequences": "count"},
    "tracking": {"sequences": "ids", "subset": "str", "max_frames": "count",
                 "max_sequences": "count"},
    "flow2015_tracking": {"tracking": "str", "raw": "str", "train_mapping": "str",
                          "tracking_mapping": "str", "image_match": "bool"},
    "eigen_test": {"split_file": "str", "poses": "bool"},
}
"""The ``[reader_options]`` of each reader (its ``sequences()`` keywords) and their kinds."""


def bad_value(where: str, key: str, value: Any, allowed: str) -> ConfigError:
    """The one-line error for ``key = value`` in ``where``."""
    return ConfigError(f"{where}: {key} = {value!r} is not allowed; {key} must be {allowed}")


def check_kind(where: str, key: str, value: Any, kind: str) -> None:
    """ConfigError unless ``value`` is of ``kind`` (a key of the kinds above)."""
    ok, allowed = _KINDS[kind]
    if not ok(value):
        raise bad_value(where, key, value, allowed)


def check_table(where: str, key: str, value: Any) -> dict:
    """``value`` as a dict; ConfigError naming ``key`` when it is not a TOML table."""
    if not isinstance(value, dict):
        raise bad_value(where, key, value, "a table")
    return value


def check_reader_options(where: str, reader: str, options: dict) -> None:
    """Check every ``[reader_options]`` key of ``reader`` and the kind of its value."""
    valid = READER_OPTIONS[reader]
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; valid keys are "
                          f"{', '.join(sorted(valid))}")
    for key, value in options.items():
        check_kind(where, key, value, valid[key])


def check_shards(where: str, shards: dict) -> None:
    """Check ``[shards]``: the codec and its level, frames_per_shard."""
    from kitti_prep.shards.schema import COMPRESSIONS, resolve_compression

    compression = shards.get("compression", "none")
    if not isinstance(compression, str) or compression not in COMPRESSIONS:
        raise bad_value(where, "compression", compression, f"one of {', '.join(COMPRESSIONS)}")
    level = shards.get("compression_opts")
    if level is not None and not _is_int(level):
        raise bad_value(where, "compression_opts", level, "an integer level 0-9")
    resolve_compression(compression, level)
    fps = shards.get("frames_per_shard", 500)
    if not _is_int(fps) or fps < 3:
        raise bad_value(where, "frames_per_shard", fps, "an integer >= 3")


def check_assign(where: str, assign: dict) -> None:
    """Check ``[assign]``: val_fraction a number in [0, 1], seed an integer."""
    fraction = assign.get("val_fraction", 0.1)
    if not _is_number(fraction) or not 0 <= fraction <= 1:
        raise bad_value(where, "val_fraction", fraction, "a number in [0, 1]")
    seed = assign.get("seed", 0)
    if not _is_int(seed):
        raise bad_value(where, "seed", seed, "an integer")
