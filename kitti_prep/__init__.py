"""kitti-prep: KITTI video to training data for self-supervised depth and object motion.

The library entry points, imported on first use (so that ``import kitti_prep`` and
``kitti-prep --help`` stay instant: nothing heavy is imported here):

- :func:`kitti_prep.build` (:func:`kitti_prep.build.builder.build`): build the shards of a split
  (the :mod:`kitti_prep.build` package, callable as that function);
- :class:`kitti_prep.ShardDataset` (:class:`kitti_prep.shards.ShardDataset`): read them;
- :func:`kitti_prep.load_pipeline` (:func:`kitti_prep.stages.pipeline_config.load_pipeline`): a
  named split's pipeline (or a TOML file's), to adjust before a build.
"""

from kitti_prep.lazy import lazy_exports

__version__ = "0.1.0"
SCHEMA_VERSION = 1

_EXPORTS = {"build": "kitti_prep.build", "ShardDataset": "kitti_prep.shards",
            "load_pipeline": "kitti_prep.stages.pipeline_config"}

__all__ = ["SCHEMA_VERSION", "__version__", *_EXPORTS]

__getattr__, __dir__ = lazy_exports(__name__, globals(), _EXPORTS)
