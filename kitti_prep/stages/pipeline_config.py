"""Pipeline configurations: one TOML per named split in ``pipelines/`` (``kitti_prep.pipelines``).

A pipeline file looks like::

    name = "flow2015"            # the split name
    reader = "flow2015"          # which reader lists the sequences
    [reader_options]             # keyword arguments of that reader's ``sequences()``
    [[stages]]                   # the stages in order; keys besides ``name`` are its parameters
    name = "decode"
    [[stages]]
    name = "resize"
    size = [192, 640]
    [shards]                     # compression, compression_opts, frames_per_shard
    [assign]                     # val_fraction, seed: train/val by sequence group

:func:`load_pipeline` takes a split name or a path to such a file and checks every key.
"""

from __future__ import annotations

import copy
import hashlib
import importlib.resources
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from kitti_prep.errors import ConfigError

READERS = ("flow2015", "flow2015_multiview", "raw", "odometry", "tracking", "flow2015_tracking",
           "eigen_test")
_TOP_KEYS = {"name", "reader", "reader_options", "stages", "shards", "assign", "description"}
_SHARD_KEYS = {"compression", "compression_opts", "frames_per_shard"}
_ASSIGN_KEYS = {"val_fraction", "seed"}


@dataclass
class PipelineConfig:
    """A resolved pipeline.

    Attributes:
        name: split name, e.g. ``"flow2015"``.
        reader: reader id (one of :data:`READERS`).
        reader_options: keyword arguments for the reader's ``sequences()``.
        stages: ``[{"name": ..., **params}, ...]`` in order.
        shards: shard options (compression, compression_opts, frames_per_shard).
        assign: train/val options (val_fraction in [0, 1], seed).
    """

    name: str
    reader: str
    reader_options: dict[str, Any] = field(default_factory=dict)
    stages: list[dict[str, Any]] = field(default_factory=list)
    shards: dict[str, Any] = field(default_factory=dict)
    assign: dict[str, Any] = field(default_factory=dict)
    source: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "reader": self.reader,
            "reader_options": self.reader_options,
            "stages": self.stages,
            "shards": self.shards,
            "assign": self.assign,
        }

    def to_json(self) -> str:
        """Canonical JSON (sorted keys): what the shards record and the hash is taken of."""
        return json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))

    def hash(self) -> str:
        """sha256 of :meth:`to_json`, hex."""
        return hashlib.sha256(self.to_json().encode()).hexdigest()

    def stage(self, name: str) -> dict[str, Any] | None:
        """The parameters of the first stage called ``name`` (without ``name``), or None."""
        for spec in self.stages:
            if spec["name"] == name:
                return {k: v for k, v in spec.items() if k != "name"}
        return None

    def with_stage_params(self, name: str, **params: Any) -> "PipelineConfig":
        """A copy with ``params`` merged into the stage ``name`` (ConfigError if absent)."""
        new = copy.deepcopy(self)
        for spec in new.stages:
            if spec["name"] == name:
                spec.update(params)
                return new
        raise ConfigError(f"pipeline {self.name!r} has no stage {name!r}")


def available_pipelines() -> list[str]:
    """Names of the pipelines installed with the package."""
    files = importlib.resources.files("kitti_prep.pipelines")
    return sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".toml"))


def load_pipeline(name_or_path: str | Path) -> PipelineConfig:
    """Load and check a pipeline by split name (installed TOML) or by file path.

    A path ending in ``.toml`` is a pipeline file; anything else is a split name, even where a
    file or folder of that name exists (``--split raw`` beside a folder ``raw``).

    Raises:
        ConfigError: unknown pipeline, unreadable TOML, or unknown keys (the valid ones are named).
    """
    path = Path(name_or_path)
    if path.suffix == ".toml":
        if not path.is_file():
            raise ConfigError(f"pipeline file {path} does not exist")
        text, source = _read_utf8(path), str(path)
    else:
        names = available_pipelines()
        if str(name_or_path) not in names:
            hint = (f" (a pipeline file must end in .toml)" if path.is_file() else "")
            raise ConfigError(f"unknown split {str(name_or_path)!r}; choose one of "
                              f"{', '.join(names)}, or give a pipeline file ending in .toml{hint}")
        res = importlib.resources.files("kitti_prep.pipelines") / f"{name_or_path}.toml"
        text, source = res.read_text(), f"kitti_prep.pipelines/{name_or_path}.toml"
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"pipeline file {source} is not valid TOML: {exc}") from None
    return parse_pipeline(data, source)


def _check_keys(section: dict, valid: set[str], where: str) -> None:
    unknown = sorted(set(section) - valid)
    if unknown:
        raise ConfigError(
            f"{where}: unknown key(s) {', '.join(unknown)}; valid keys are {', '.join(sorted(valid))}")


def _read_utf8(path: Path) -> str:
    """The text of a pipeline file; ConfigError naming the first byte that is not UTF-8."""
    data = path.read_bytes()
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        raise ConfigError(f"pipeline file {path} is not UTF-8 text: byte 0x{data[exc.start]:02x} "
                          f"at offset {exc.start} (line {line}); TOML files are UTF-8") from None


def parse_pipeline(data: dict[str, Any], source: str = "<dict>") -> PipelineConfig:
    """Check a pipeline given as a dict (the parsed TOML); see :func:`load_pipeline`.

    Every key is checked for its type and range, and the stages for their order
    (:mod:`kitti_prep.stages.config_types`, :mod:`kitti_prep.stages.checks`), so that a bad
    pipeline is refused before anything is written.

    Raises:
        ConfigError: one line naming the key, its value and what is allowed.
    """
    from kitti_prep.stages.config_types import (bad_value, check_assign,
                                                check_reader_options, check_shards, check_table)
    from kitti_prep.stages.checks import check_stages

    where = f"pipeline {source}"
    _check_keys(data, _TOP_KEYS, where)
    for key in ("name", "reader"):
        if not isinstance(data.get(key), str):
            raise bad_value(where, key, data.get(key), "a string")
    if "description" in data and not isinstance(data["description"], str):
        raise bad_value(where, "description", data["description"], "a string")
    if data["reader"] not in READERS:
        raise ConfigError(
            f"{where}: unknown reader {data['reader']!r}; choose one of {', '.join(READERS)}")
    options = dict(check_table(where, "reader_options", data.get("reader_options", {})))
    check_reader_options(f"{where} [reader_options]", data["reader"], options)
    stages = data.get("stages", [])
    check_stages(where, stages)
    shards = dict(check_table(where, "shards", data.get("shards", {})))
    _check_keys(shards, _SHARD_KEYS, f"{where} [shards]")
    check_shards(f"{where} [shards]", shards)
    assign = dict(check_table(where, "assign", data.get("assign", {})))
    _check_keys(assign, _ASSIGN_KEYS, f"{where} [assign]")
    check_assign(f"{where} [assign]", assign)
    return PipelineConfig(
        name=data["name"],
        reader=data["reader"],
        reader_options=options,
        stages=[dict(s) for s in stages],
        shards={"compression": "none", "compression_opts": None, "frames_per_shard": 500, **shards},
        assign={"val_fraction": float(assign.get("val_fraction", 0.1)),
                "seed": int(assign.get("seed", 0))},
        source=source,
    )


def check_pipeline(config: PipelineConfig) -> None:
    """Check a :class:`PipelineConfig` as :func:`parse_pipeline` checks a parsed file (for one
    built or changed in Python, e.g. by :meth:`PipelineConfig.with_stage_params`).

    Raises:
        ConfigError: see :func:`parse_pipeline`.
    """
    parse_pipeline(config.to_dict(), config.source or config.name)
