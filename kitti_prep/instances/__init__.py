"""Instance masks: COCO JSON in/out, temporal alignment over triplets, Mask R-CNN runner.

The names in ``__all__`` are importable from here (``from kitti_prep.instances import MaskIndex``);
each is imported from its module on first use, so importing the package stays light (only
``load_maskrcnn`` and ``segment_to_coco`` need torch).

Modules (only :mod:`~kitti_prep.instances.maskrcnn` needs torch):

* :mod:`~kitti_prep.instances.coco`: :class:`~kitti_prep.instances.coco.MaskIndex` (read any
  Mask R-CNN's COCO JSON, index it by image), from :mod:`~kitti_prep.instances.coco_parse` (the
  file, its images, categories and keep rules) and :mod:`~kitti_prep.instances.segmentation`
  (RLE and polygons to masks and back); :func:`~kitti_prep.instances.coco_write.write_coco`.
* :mod:`~kitti_prep.instances.align`: :func:`~kitti_prep.instances.align.align_triplet`, with the
  thresholds in :class:`~kitti_prep.instances.params.AlignParams`.
* :mod:`~kitti_prep.instances.predict`: candidates from predicted motion (fast and partly hidden
  objects); :mod:`~kitti_prep.instances.occlusion`: which of two touching masks is nearer;
  :mod:`~kitti_prep.instances.crops`: masks as bounding-box crops.
* :mod:`~kitti_prep.instances.struct2depth`: the struct2depth rule, the baseline.
* :mod:`~kitti_prep.instances.stage`: ``make_align_stage(**params)``, the stage behind the
  pipeline's ``instances`` (:func:`kitti_prep.stages.registry.make_instances_stage`).
* :mod:`~kitti_prep.instances.maskrcnn`: torchvision Mask R-CNN from a local weights file.
"""

from kitti_prep.lazy import lazy_exports

_EXPORTS = {
    "MaskIndex": "kitti_prep.instances.coco",
    "write_coco": "kitti_prep.instances.coco_write",
    "encode_mask": "kitti_prep.instances.segmentation",
    "decode_segmentation": "kitti_prep.instances.segmentation",
    "check_masks_file": "kitti_prep.instances.coco",
    "COCO_NAMES": "kitti_prep.instances.coco_parse",
    "AlignParams": "kitti_prep.instances.params",
    "align_triplet": "kitti_prep.instances.align",
    "make_align_stage": "kitti_prep.instances.stage",
    "load_maskrcnn": "kitti_prep.instances.maskrcnn",
    "segment_to_coco": "kitti_prep.instances.maskrcnn",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, globals(), _EXPORTS)
