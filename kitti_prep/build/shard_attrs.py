"""The file attributes of a build's shards, and the pipeline facts they come from."""

from __future__ import annotations

from typing import Any

from kitti_prep import SCHEMA_VERSION, __version__
from kitti_prep.stages.pipeline_config import PipelineConfig


def output_size(config: PipelineConfig) -> tuple[int, int]:
    """The stored image size ``(height, width)``: the ``resize`` stage's, else 192x640."""
    return tuple((config.stage("resize") or {}).get("size", (192, 640)))


def egomotion_source(config: PipelineConfig) -> str:
    """Where the triplets' ego-motion comes from: ``"vo"``, ``"gt"`` or ``"none"``."""
    return (config.stage("egomotion") or {}).get("source", "none")


def shard_attributes(config: PipelineConfig, config_hash: str, created: str) -> dict[str, Any]:
    """The file attributes of a shard built with ``config`` (see DESIGN.md, HDF5 shards).

    Args:
        config: the resolved pipeline.
        config_hash: its hash (``config.hash()``, computed once per build).
        created: the build's creation stamp (fixed per output folder, so reruns are identical).

    Returns:
        ``schema_version``, ``package_version``, ``config`` (JSON), ``config_hash``,
        ``egomotion_source``, ``created`` and ``split``, for :class:`kitti_prep.shards.ShardWriter`.
    """
    return {
        "schema_version": SCHEMA_VERSION,
        "package_version": __version__,
        "config": config.to_json(),
        "config_hash": config_hash,
        "egomotion_source": egomotion_source(config),
        "created": created,
        "split": config.name,
    }
