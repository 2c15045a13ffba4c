"""Byte-identity of the build outputs against the hashes in tests/data/build_hashes.json.

Builds (see tests/tools/build_hashes.py): ``demo`` is what ``kitti-prep demo`` builds with its
defaults (4 synthetic scene flow 2015 scenes, VO, noisy masks; the slow one), ``raw`` two small
synthetic raw drives with their masks plus ``kitti-prep odometry``'s pose file of one drive.
After a change that is meant to change the outputs, re-record with
``nice -n 19 .venv/bin/python tests/tools/build_hashes.py --record``.
"""

import importlib.util
import json
from pathlib import Path

import pytest

_TOOL = Path(__file__).resolve().parent / "tools" / "build_hashes.py"


def _tool():
    spec = importlib.util.spec_from_file_location("kitti_prep_build_hashes", _TOOL)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("group", ["raw", "demo"])
def test_build_outputs_byte_identical_to_recorded(group, tmp_path):
    tool = _tool()
    recorded = json.loads(tool.HASHES.read_text())
    built = tool.build_hashes(tmp_path, groups=(group,))
    expected = {g: recorded[g] for g in built}
    assert tool.differences(expected, built) == [], (
        f"the {group} build's outputs changed; if that is intended, re-record with "
        "tests/tools/build_hashes.py --record")
