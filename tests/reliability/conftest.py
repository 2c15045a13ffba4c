"""Fixtures of the reliability tests (their helpers are in reliability_helpers.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from .reliability_helpers import cli_args, pipeline_toml

from ..fake_kitti import make_odometry_tree


@pytest.fixture(scope="session")
def odo_tree(tmp_path_factory) -> Path:
    """A 30-frame odometry sequence (40x120 grey), in 5 tasks of 6 frames at frames_per_shard 6."""
    return make_odometry_tree(tmp_path_factory.mktemp("odo") / "odometry", frames=30)


@pytest.fixture(scope="session")
def odo_pipeline(tmp_path_factory) -> Path:
    """The odometry pipeline with 6 frames per shard (several tasks on a small tree)."""
    from kitti_prep.stages.pipeline_config import load_pipeline

    text = load_pipeline("odometry").to_dict()
    path = tmp_path_factory.mktemp("pipe") / "odometry_small.toml"
    path.write_text(pipeline_toml(text, frames_per_shard=6))
    return path


@pytest.fixture(scope="session")
def reference(odo_tree, odo_pipeline, tmp_path_factory) -> Path:
    """An uninterrupted in-process build of ``odo_tree`` (the expected bytes)."""
    from kitti_prep.cli import main

    out = tmp_path_factory.mktemp("ref") / "out"
    assert main(cli_args(odo_tree, out, split=odo_pipeline)) == 0
    return out
