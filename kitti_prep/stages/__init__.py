"""The stages of a build and the pipeline that orders them.

A pipeline is a TOML file (the named splits' are in the repository's ``pipelines/``, installed
as ``kitti_prep.pipelines``) that names a reader and a list of stages with their parameters.

* :mod:`~kitti_prep.stages.pipeline_config`: :class:`PipelineConfig` and :func:`load_pipeline`
  (also ``kitti_prep.load_pipeline``), the TOML read and checked;
* :mod:`~kitti_prep.stages.config_types`, :mod:`~kitti_prep.stages.checks`: the checks at load
  (value types key by key; stage names, order and parameters);
* :mod:`~kitti_prep.stages.registry`: the named stages (``decode``, ``resize``, ``egomotion``,
  ``instances``, ...), a dict from names to factories;
* :mod:`~kitti_prep.stages.runner`: the tiny runner that chains stages over an iterator of
  records, and its per-stage timer;
* :mod:`~kitti_prep.stages.depth_gt`: the ``depth_gt`` stage (sparse metric depth, off by
  default).

The records that flow between stages are in :mod:`kitti_prep.sample`; the readers that make the
first ones are in :mod:`kitti_prep.io`, and the build that runs a pipeline is
:mod:`kitti_prep.build`.
"""

from kitti_prep.lazy import lazy_exports

_EXPORTS = {"PipelineConfig": "kitti_prep.stages.pipeline_config",
            "load_pipeline": "kitti_prep.stages.pipeline_config",
            "PIPELINE_STAGES": "kitti_prep.stages.registry"}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, globals(), _EXPORTS)
