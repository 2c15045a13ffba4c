"""SIGKILL of a build process at chosen points, then a rerun: byte-identical output, no leftovers.

The bench (tests/bench/bench_scale.py --kills N) does the same at many random points.
"""

from __future__ import annotations

import pytest

from .reliability_helpers import (ENV, REPO, cli_args, cli_command, leftovers, output_files,
                                 seed_created)
from .killing import kill_build
from kitti_prep.cli import main


@pytest.mark.parametrize("workers, points", [
    (1, [("frame", 3), ("frame", 8), ("tmp", 1), ("lock", 0.05)]),
    (2, [("tmp", 1), ("lock", 0.2)]),
], ids=["in-process", "pool-of-2"])
def test_build_killed_repeatedly_then_rerun_is_byte_identical(odo_tree, odo_pipeline, reference,
                                                              tmp_path, workers, points):
    out = tmp_path / "out"
    seed_created(reference, out)
    args = cli_args(odo_tree, out, "--workers", str(workers), split=odo_pipeline)
    kills = [kill_build(cli_command(*args), out, point, ENV, REPO) for point in points]
    assert all(k["killed"] for k, p in zip(kills, points) if p[0] == "frame")
    assert any(k["killed"] for k in kills)
    assert all(k["orphans"] == [] for k in kills)  # pool workers die with their build
    if workers > 1:
        assert max(k["children"] for k in kills) >= workers
    assert main(args) == 0
    assert output_files(out) == output_files(reference)
    assert leftovers(out) == []
