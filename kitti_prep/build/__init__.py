"""The build: a split's KITTI tree through the stages into shards and a manifest.

``kitti_prep.build(config, root, out)`` builds; this package is that function's home and is
callable as it (``kitti_prep.build`` *is* this package, so that ``kitti_prep.build.tasks`` and
``import kitti_prep.build.tasks`` work beside the call). The plain function is
:func:`kitti_prep.build.builder.build`, also importable as ``from kitti_prep.build import build``.

The way of a build, a module each:

* :mod:`~kitti_prep.build.builder`: ``build()`` and its :class:`BuildReport`;
* :mod:`~kitti_prep.build.planning`: where the split lives, its sequences and its tasks;
* :mod:`~kitti_prep.build.counts`: how the sample counts arise from frame numbers alone
  (``kitti-prep plan``);
* :mod:`~kitti_prep.build.tasks`: one task's frames through the stages into one shard;
* :mod:`~kitti_prep.build.executors`: where tasks run (here, a process pool, a Dask cluster);
* :mod:`~kitti_prep.build.identity`: what makes a shard, so that a rerun reuses only unchanged ones;
* :mod:`~kitti_prep.build.output_folder`: the output folder's lock, stamps, space and rerun checks;
* :mod:`~kitti_prep.build.shard_attrs`, :mod:`~kitti_prep.build.egomotion_stats`,
  :mod:`~kitti_prep.build.split_facts`, :mod:`~kitti_prep.build.subsets`: what the shards and the
  manifest record (file attributes, VO statistics, split reports, the train/val assignment).

The stages themselves and the pipeline that orders them are in :mod:`kitti_prep.stages`.
"""

import sys
import types
from typing import Any

from kitti_prep.lazy import lazy_exports

_EXPORTS = {"build": "kitti_prep.build.builder", "BuildReport": "kitti_prep.build.builder"}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, globals(), _EXPORTS)


class _CallableBuildPackage(types.ModuleType):
    """This package's type: a module that calls :func:`kitti_prep.build.builder.build`."""

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        from kitti_prep.build.builder import build

        return build(*args, **kwargs)

    @property
    def __signature__(self) -> Any:  # what inspect.signature and help() show for the call
        import inspect

        from kitti_prep.build.builder import build

        return inspect.signature(build)


sys.modules[__name__].__class__ = _CallableBuildPackage
