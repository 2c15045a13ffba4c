"""torchvision Mask R-CNN from a LOCAL weights file, batched over images, to COCO JSON.

The only module of :mod:`kitti_prep.instances` that imports torch/torchvision (extra
``[maskrcnn]``). Nothing is ever downloaded: the network is built with ``weights=None,
weights_backbone=None`` and loads a ``state_dict`` saved with ``torch.save`` (e.g. torchvision's
``maskrcnn_resnet50_fpn_coco-bf2d0c1e.pth``). torchvision's labels are COCO category ids
(car 3, bus 6, truck 8), written unchanged.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from kitti_prep.errors import (
    TORCH_INSTALL_HINT,
    ConfigError,
    DataLayoutError,
    MaskError,
    TorchMissingError,
)
from kitti_prep.instances.coco_write import write_coco
from kitti_prep.instances.segmentation import encode_mask

__all__ = ["load_maskrcnn", "segment_images", "segment_to_coco"]


def load_maskrcnn(weights: str | os.PathLike, device: str = "cpu", *, min_size: int = 800,
                  max_size: int = 1333, detections_per_img: int = 100):
    """Build ``maskrcnn_resnet50_fpn`` and load a local state_dict.

    Args:
        weights: file written by ``torch.save(model.state_dict())`` (a dict with the key
            ``model`` or ``state_dict`` holding it is accepted too).
        device: ``"cpu"`` or ``"cuda"`` (``"cuda:N"``).
        min_size, max_size: torchvision's internal resize bounds, pixels (defaults as trained).
        detections_per_img: most detections kept per image.

    Returns:
        The model in eval mode on ``device``.

    Raises:
        DataLayoutError: ``weights`` does not exist.
        ConfigError: CUDA requested but not available, or the file is not a Mask R-CNN
            ResNet-50-FPN state_dict with 91 COCO classes.
    """
    path = Path(weights)
    if not path.is_file():
        raise DataLayoutError(f"Mask R-CNN weights file {path} does not exist (download "
                              f"torchvision's maskrcnn_resnet50_fpn weights once and pass the file)")
    try:
        import torch
        from torchvision.models.detection import maskrcnn_resnet50_fpn
    except ImportError as exc:
        raise TorchMissingError(f"kitti-prep segment needs torch and torchvision ({exc}); "
                                f"install them with {TORCH_INSTALL_HINT}", name="torch") from None
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError("--device cuda requested but CUDA is not available; use --device cpu")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a bad file
        raise ConfigError(f"cannot read Mask R-CNN weights {path}: {exc}") from None
    if isinstance(state, dict):
        for key in ("model", "state_dict"):
            if isinstance(state.get(key), dict):
                state = state[key]
    if not isinstance(state, dict):
        raise ConfigError(f"{path} does not hold a state_dict (got {type(state).__name__})")
    model = maskrcnn_resnet50_fpn(weights=None, weights_backbone=None, num_classes=91,
                                  min_size=min_size, max_size=max_size,
                                  box_detections_per_img=detections_per_img)
    try:
        model.load_state_dict(state)
    except RuntimeError as exc:
        first = str(exc).splitlines()[0] if str(exc) else ""
        raise ConfigError(f"{path} is not a maskrcnn_resnet50_fpn state_dict with 91 COCO "
                          f"classes: {first}") from None
    return model.eval().to(device)


def _detections(out: dict, image_id: int, score_min: float, mask_threshold: float) -> list[dict]:
    scores = out["scores"].detach().cpu().numpy()
    keep = np.flatnonzero(scores >= score_min)
    if keep.size == 0:
        return []
    labels = out["labels"].detach().cpu().numpy()[keep]
    masks = (out["masks"][keep, 0] >= mask_threshold).cpu().numpy()
    return [{"image_id": image_id, "category_id": int(labels[k]), "score": float(scores[i]),
             "segmentation": encode_mask(masks[k])} for k, i in enumerate(keep)]


def segment_images(model, items: Sequence[tuple[str, str]], *, batch: int = 2,
                   score_min: float = 0.5, mask_threshold: float = 0.5,
                   progress: bool = True) -> tuple[list[dict], list[dict]]:
    """Run Mask R-CNN over images, ``batch`` at a time.

    Args:
        model: from :func:`load_maskrcnn`.
        items: (file_name relative to the split root, path to read) per image.
        batch: images per forward pass (>= 1).
        score_min: detections below this score are not written.
        mask_threshold: probability above which a mask pixel is inside.
        progress: show a tqdm bar on stderr.

    Returns:
        ``(images, detections)`` for :func:`kitti_prep.instances.coco_write.write_coco`: image dicts
        (``id`` 1.., ``file_name``, ``height``, ``width``) and detections with RLE segmentations
        at each image's native size.

    Raises:
        ConfigError: ``batch`` < 1.
    """
    import torch
    from tqdm import tqdm

    from kitti_prep.io.images import read_rgb

    if batch < 1:
        raise ConfigError(f"--batch must be >= 1, got {batch}")
    device = next(model.parameters()).device
    images: list[dict] = []
    detections: list[dict] = []
    bar = tqdm(total=len(items), unit="img", desc="segment", disable=not progress, leave=False)
    try:
        for start in range(0, len(items), batch):
            chunk = items[start:start + batch]
            tensors = []
            for rel, path in chunk:
                rgb = read_rgb(path)
                images.append({"id": len(images) + 1, "file_name": rel,
                               "height": int(rgb.shape[0]), "width": int(rgb.shape[1])})
                tensors.append(torch.from_numpy(np.ascontiguousarray(rgb.transpose(2, 0, 1)))
                               .to(device).float().div_(255.0))
            with torch.inference_mode():
                outputs = model(tensors)
            for img, out in zip(images[-len(chunk):], outputs):
                detections.extend(_detections(out, img["id"], score_min, mask_threshold))
            bar.update(len(chunk))
    finally:
        bar.close()
    return images, detections


def segment_to_coco(items: Sequence[tuple[str, str]], weights: str | os.PathLike,
                    out: str | os.PathLike, *, device: str = "cpu", batch: int = 2,
                    score_min: float = 0.5, progress: bool = True,
                    model_options: dict[str, Any] | None = None) -> dict[str, int]:
    """Segment images with a local Mask R-CNN and write the COCO JSON (atomic).

    Args:
        items: (file_name relative to the split root, path) per image.
        weights: local state_dict file.
        out: output JSON path.
        device, batch, score_min, progress: see :func:`load_maskrcnn`, :func:`segment_images`.
        model_options: extra keyword arguments of :func:`load_maskrcnn` (``min_size``, ...).

    Returns:
        ``{"images": n, "detections": n}``.

    Raises:
        MaskError: no images to segment.
    """
    if not items:
        raise MaskError("no images to segment (the split lists no frames)")
    model = load_maskrcnn(weights, device, **(model_options or {}))
    images, detections = segment_images(model, items, batch=batch, score_min=score_min,
                                        progress=progress)
    write_coco(out, images, detections)
    return {"images": len(images), "detections": len(detections)}
