"""Facts of a split that a build records in its manifest: split reports and counts.

- :func:`split_info`: the raw split's leakage report, the flow2015_tracking split's pairs, the
  eigen_test split's listed frames that are not there (also :func:`split_warnings`);
- :func:`split_counts`: how the triplet counts arise from the listed frames
  (:mod:`kitti_prep.build.counts`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from kitti_prep.stages.pipeline_config import PipelineConfig
from kitti_prep.sample import SequenceSpec


def split_info(config: PipelineConfig, root: Path) -> dict[str, Any]:
    """Split-specific facts for the manifest (the raw split's leakage report, the pairs that
    the flow2015_tracking split found and how each tracking sequence was located)."""
    if config.reader == "raw" and config.reader_options.get("exclude_flow2015", True):
        from kitti_prep.io.raw import leakage_report

        return {"leakage": leakage_report(root)}
    if config.reader == "flow2015_tracking":
        from kitti_prep.io.flow2015_tracking import report

        return {"flow2015_tracking": report(root, **config.reader_options)}
    if config.reader == "eigen_test":
        from kitti_prep.io.eigen_test import report

        return {"eigen_test": report(root, **config.reader_options)}
    return {}


SHOWN_WARNINGS = 10
"""How many missing frames :func:`split_warnings` names before it gives only the count."""


def split_warnings(config: PipelineConfig, root: Path) -> list[str]:
    """Lines a build prints before it starts: the listed frames that an ``eigen_test`` build
    cannot make (not there), the first :data:`SHOWN_WARNINGS` by name, then their count."""
    if config.reader != "eigen_test":
        return []
    from kitti_prep.io.eigen_test import report

    facts = report(root, **config.reader_options)
    missing = facts["missing"]
    lines = [f"eigen_test: not built: {line}" for line in missing[:SHOWN_WARNINGS]]
    if missing:
        lines.append(f"eigen_test: {len(missing)} of the {facts['listed']} listed frames are not "
                     f"there (all in manifest.json info.eigen_test.missing); building the "
                     f"{facts['centres']} that are, {facts['lone']} of them without a neighbour")
    return lines


def split_counts(config: PipelineConfig, specs: list[SequenceSpec], info: dict) -> dict:
    """How the build's triplet counts arise from the listed frames (``kitti_prep.build.counts``);
    ``info`` is :func:`split_info`'s result (its leakage report names the excluded drives)."""
    from kitti_prep.build.counts import counts_from_specs

    leakage = info.get("leakage")
    if leakage:
        return counts_from_specs(config, specs, leakage["excluded_drives"],
                                 "scene flow 2015 drives (train_mapping.txt)")
    return counts_from_specs(config, specs)
