"""Byte-identity of the build outputs against the hashes in tests/data/build_hashes.json.

Builds (see tests/tools/build_hashes.py): ``demo`` is what ``kitti-prep demo`` builds with its
defaults (4 synthetic scene flow 2015 scenes, VO, noisy masks; the slow one), ``raw`` two small
synthetic raw drives with their masks plus ``kitti-prep odometry``'s pose file of one drive.
After a change that is meant to change the outputs, re-record with
``nice -n 19 .venv/bin/python tests/tools/build_hashes.py --record``; a build passes when it
equals one of the recorded variants (one per kind of machine: floats differ in their last bits
between CPUs and library builds; ``--add-variant`` adds a machine's).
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
    built = tool.build_hashes(tmp_path, groups=(group,))
    assert tool.closest_differences(tool.load_variants(), built) == [], (
        f"the {group} build's outputs equal no recorded variant; if the change is intended, "
        "re-record with tests/tools/build_hashes.py --record (and --add-variant on each other "
        "kind of machine); if only the machine is new, --add-variant")


def test_a_build_passes_when_it_equals_any_recorded_variant():
    tool = _tool()
    variants = [{"environment": {}, "hashes": {"raw": {"a": "1"}, "odometry": {"p": "x"}}},
                {"environment": {}, "hashes": {"raw": {"a": "2"}, "odometry": {"p": "y"}}}]
    assert tool.closest_differences(variants, {"raw": {"a": "2"}, "odometry": {"p": "x"}}) == []
    assert tool.closest_differences(variants, {"raw": {"a": "3"}}) == [
        "raw/a: recorded 1, built 3"]


def test_the_single_variant_file_form_still_reads(tmp_path):
    tool = _tool()
    old = tmp_path / "hashes.json"
    old.write_text(json.dumps({"raw": {"a": "1"}}))
    assert tool.load_variants(old) == [{"environment": {}, "hashes": {"raw": {"a": "1"}}}]
