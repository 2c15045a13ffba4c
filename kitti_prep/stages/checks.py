"""The ``[[stages]]`` of a pipeline checked at load: names, order and parameter types.

Records are frames up to ``triplets`` and triplets after it (:mod:`kitti_prep.stages.registry`), so
a stage that needs frames cannot follow ``triplets`` and one that needs triplets cannot precede
it. Each stage appears at most once; ``decode`` and ``triplets`` are required. Parameters are
checked the way the stage factories check them, without building a stage.
"""

from __future__ import annotations

from typing import Any

from kitti_prep.stages.config_types import bad_value
from kitti_prep.errors import ConfigError

STAGE_NAMES = ("decode", "egomotion", "triplets", "instances", "depth_gt", "resize")
REQUIRED = ("decode", "triplets")
BEFORE = (("decode", "egomotion"), ("decode", "triplets"), ("egomotion", "triplets"),
          ("triplets", "instances"), ("triplets", "resize"), ("instances", "resize"),
          ("triplets", "depth_gt"))
"""``(a, b)``: where both are in a pipeline, ``a`` must come before ``b`` (``b`` needs what ``a``
makes: pixels, frames, triplets, or masks at native size)."""
EGOMOTION_SOURCES = ("gt", "vo", "none")


def check_stages(where: str, stages: Any) -> None:
    """ConfigError naming the stage(s) at fault for a bad ``[[stages]]`` list.

    Args:
        where: ``"pipeline <source>"``, the start of every message.
        stages: the parsed ``stages`` value.
    """
    if not isinstance(stages, list) or not all(isinstance(s, dict) for s in stages):
        raise bad_value(where, "stages", stages, "a list of [[stages]] tables")
    names = []
    for i, spec in enumerate(stages):
        name = spec.get("name")
        if not isinstance(name, str) or name not in STAGE_NAMES:
            raise ConfigError(f"{where}: unknown stage {name!r} (stage {i + 1}); valid stages are "
                              f"{', '.join(STAGE_NAMES)}")
        if name in names:
            raise ConfigError(f"{where}: stage {name!r} appears twice (stages "
                              f"{names.index(name) + 1} and {i + 1}); each stage runs once")
        names.append(name)
        params = {k: v for k, v in spec.items() if k != "name"}
        _check_params(f"{where} stage {name!r}", name, params)
    for name in REQUIRED:
        if name not in names:
            raise ConfigError(f"{where}: no {name!r} stage; stages are "
                              f"{', '.join(names) or 'none'}, and a build needs "
                              f"{' and '.join(REQUIRED)}")
    for first, then in BEFORE:
        if first in names and then in names and names.index(first) > names.index(then):
            raise ConfigError(f"{where}: stage {then!r} (stage {names.index(then) + 1}) needs "
                              f"{first!r} before it, but {first!r} is stage "
                              f"{names.index(first) + 1}")


def no_params(where: str, params: dict, valid: tuple[str, ...] = ()) -> None:
    """ConfigError naming the parameters of ``params`` that are not in ``valid``."""
    unknown = sorted(set(params) - set(valid))
    if unknown:
        raise ConfigError(f"{where}: unknown parameter(s) {', '.join(unknown)}; valid: "
                          f"{', '.join(valid) or 'none'}")


def _prefixed(where: str, check, params: dict) -> None:
    """Run another module's parameter check, its message led by ``where``."""
    try:
        check(params)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def _check_params(where: str, name: str, params: dict) -> None:
    if name == "decode":
        no_params(where, params, ("gt", "prefetch"))
        if "gt" in params and not isinstance(params["gt"], bool):
            raise bad_value(where, "gt", params["gt"], "true or false")
        prefetch = params.get("prefetch", 2)
        if isinstance(prefetch, bool) or not isinstance(prefetch, int) or prefetch < 0:
            raise bad_value(where, "prefetch", prefetch, "an integer >= 0")
    elif name == "egomotion":
        source = params.get("source", "vo")
        if not isinstance(source, str) or source not in EGOMOTION_SOURCES:
            raise bad_value(where, "source", source, f"one of {', '.join(EGOMOTION_SOURCES)}")
        rest = {k: v for k, v in params.items() if k != "source"}
        if source == "vo":
            from kitti_prep.odometry.vo import check_params

            _prefixed(where, check_params, rest)
        else:
            no_params(f"{where} (source={source})", rest, ("source",))
    elif name == "triplets":
        no_params(where, params)
    elif name == "instances":
        from kitti_prep.instances.params import AlignParams

        _prefixed(where, AlignParams.from_dict, params)
    elif name == "depth_gt":
        from kitti_prep.stages.depth_gt import SOURCES

        no_params(where, params, ("source", "annotated_root"))
        source = params.get("source", "velodyne")
        if not isinstance(source, str) or source not in SOURCES:
            raise bad_value(where, "source", source, f"one of {', '.join(SOURCES)}")
        root = params.get("annotated_root")
        if root is not None and not isinstance(root, str):
            raise bad_value(where, "annotated_root", root, "a folder path (a string)")
        if (source == "annotated") != (root is not None):
            raise ConfigError(f"{where}: annotated_root goes with source = \"annotated\" (the "
                              "folder holding train/ and val/ of data_depth_annotated.zip)")
    else:
        no_params(where, params, ("size",))
        size = params.get("size", [192, 640])
        if not (isinstance(size, (list, tuple)) and len(size) == 2
                and all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in size)):
            raise bad_value(where, "size", size, "[height, width], two integers > 0")
