"""ObjMotion-net's side of a batch: which instances it sees, their masked crops or images, and the
pseudo motions it predicts for them.

An instance is a label id of frame t with a class (car, bus, truck) in the batch's
``instance_class``; ObjMotion-net sees it through its masks at t-1, t and t+1, either as the
crop around them (``--obj-input crop``, default; :func:`instance_crops`) or as the paper's
whole masked image (:func:`masked_triplets`). The loss terms that use the pseudo motions are
:mod:`kitti_prep.train.loss_terms`.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from kitti_prep.train.objmotion_net import (
    CROP_SIZE,
    ObjMotionNet,
    matrix_to_motion,
    motion_to_matrix,
    pseudo_motion,
)


def select_instances(labels_t: torch.Tensor, classes: torch.Tensor, limit: int):
    """Instances that ObjMotion-net predicts: a class > 0 and pixels in frame t.

    Args:
        labels_t: (B, H, W) label map of frame t.
        classes: (B, M) class per id 1..M (0 unused).
        limit: most instances returned (first by image, then id).

    Returns:
        ``(batch_index, instance_id)``, two (N,) long tensors.
    """
    b, m = classes.shape
    ids = torch.arange(1, m + 1, device=labels_t.device)
    present = (labels_t.reshape(b, 1, -1) == ids.view(1, m, 1)).any(-1) & (classes > 0)
    bi, ii = torch.nonzero(present, as_tuple=True)
    return bi[:limit], (ii + 1)[:limit]


def masked_triplets(left: torch.Tensor, labels: torch.Tensor, batch_index: torch.Tensor,
                    instance_id: torch.Tensor) -> torch.Tensor:
    """ObjMotion-net input: each instance's frames multiplied by that frame's mask.

    Args:
        left: (B, 3, 3, H, W) left frames t-1, t, t+1, float.
        labels: (B, 3, H, W) label maps of those frames.
        batch_index, instance_id: (N,) from :func:`select_instances`.

    Returns:
        (N, 9, H, W) masked triplets.
    """
    return _apply_masks(left[batch_index], instance_masks(labels, batch_index, instance_id))


def instance_masks(labels: torch.Tensor, batch_index: torch.Tensor,
                   instance_id: torch.Tensor) -> torch.Tensor:
    """(N, 3, H, W) bool: each instance's mask in each frame of its sample (arguments as
    :func:`masked_triplets`)."""
    return labels[batch_index] == instance_id.view(-1, 1, 1, 1)


def _apply_masks(frames: torch.Tensor, masks: torch.Tensor) -> torch.Tensor:
    """(N, 3, 3, H, W) frames times (N, 3, H, W) masks -> (N, 9, H, W)."""
    return (frames * masks[:, :, None].to(frames.dtype)).flatten(1, 2)


CROP_MARGIN = 0.1  # of the box's size on each side: the object's outline stays inside the crop


CROP_MIN_PX = 8.0  # smallest box side, pixels of the input image


def instance_boxes(masks: torch.Tensor) -> torch.Tensor:
    """Box around each instance's masks of all frames, widened by :data:`CROP_MARGIN` on each
    side and to at least :data:`CROP_MIN_PX`.

    Args:
        masks: (N, F, H, W) bool, each instance's mask in each frame.

    Returns:
        (N, 4) float ``(x0, y0, x1, y1)``: pixel edges (pixel ``i`` spans ``[i, i + 1]``); an
        instance without a pixel gets the whole image.
    """
    h, w = masks.shape[-2:]
    any_f = masks.any(1)  # (N, H, W)
    cols, rows = any_f.any(1), any_f.any(2)  # (N, W), (N, H)
    empty = ~cols.any(1)

    def span(hit: torch.Tensor, size: int) -> tuple[torch.Tensor, torch.Tensor]:
        idx = torch.arange(size, device=hit.device, dtype=torch.float32)
        lo = torch.where(hit, idx, float(size)).amin(1)
        hi = torch.where(hit, idx + 1, 0.0).amax(1)
        half = torch.clamp((hi - lo) * (0.5 + CROP_MARGIN), min=CROP_MIN_PX / 2)
        mid = (lo + hi) / 2
        return torch.where(empty, 0.0, mid - half), torch.where(empty, float(size), mid + half)

    x0, x1 = span(cols, w)
    y0, y1 = span(rows, h)
    return torch.stack([x0, y0, x1, y1], 1)


def instance_crops(left: torch.Tensor, labels: torch.Tensor, K: torch.Tensor,
                   batch_index: torch.Tensor, instance_id: torch.Tensor,
                   size: tuple[int, int] = CROP_SIZE) -> torch.Tensor:
    """ObjMotion-net's ``"crop"`` input: each instance's masked triplet resampled from its box
    (:func:`instance_boxes`) to ``size``, with the viewing ray of every crop pixel.

    Args:
        left: (B, 3, 3, H, W) left frames t-1, t, t+1, float.
        labels: (B, 3, H, W) label maps of those frames.
        K: (B, 3, 3) intrinsics of those frames (pixel centres at integer coordinates).
        batch_index, instance_id: (N,) from :func:`select_instances`.
        size: crop (height, width).

    Returns:
        (N, 11, h, w): 9 channels of masked RGB (frames t-1, t, t+1; bilinear, zero outside
        the image), then ``(u - cx) / fx`` and ``(v - cy) / fy`` at each crop pixel's centre.
    """
    masks = instance_masks(labels, batch_index, instance_id)  # (N, 3, H, W)
    h, w = labels.shape[-2:]
    x = _apply_masks(left[batch_index], masks)
    box = instance_boxes(masks)  # (N, 4) pixel edges
    ch, cw = size
    tj = (torch.arange(cw, device=x.device, dtype=x.dtype) + 0.5) / cw  # (cw,) in (0, 1)
    ti = (torch.arange(ch, device=x.device, dtype=x.dtype) + 0.5) / ch
    ex = box[:, 0:1] + tj * (box[:, 2:3] - box[:, 0:1])  # (N, cw) edge coordinates
    ey = box[:, 1:2] + ti * (box[:, 3:4] - box[:, 1:2])  # (N, ch)
    gx = (2 * ex / w - 1)[:, None, :].expand(-1, ch, cw)  # grid_sample, align_corners=False
    gy = (2 * ey / h - 1)[:, :, None].expand(-1, ch, cw)
    crops = F.grid_sample(x, torch.stack([gx, gy], -1), mode="bilinear", padding_mode="zeros",
                          align_corners=False)
    Kn = K[batch_index].to(x.dtype)
    u, v = ex - 0.5, ey - 0.5  # pixel-centre coordinates
    ray_x = ((u - Kn[:, 0, 2:3]) / Kn[:, 0, 0:1])[:, None, :].expand(-1, ch, cw)
    ray_y = ((v - Kn[:, 1, 2:3]) / Kn[:, 1, 1:2])[:, :, None].expand(-1, ch, cw)
    return torch.cat([crops, ray_x[:, None], ray_y[:, None]], 1)


def objmotion_input(obj_net: ObjMotionNet, left: torch.Tensor, labels: torch.Tensor,
                    K: torch.Tensor, batch_index: torch.Tensor,
                    instance_id: torch.Tensor) -> torch.Tensor:
    """The image input of ``obj_net``'s ``input_mode``: :func:`instance_crops` or
    :func:`masked_triplets` (arguments as :func:`instance_crops`)."""
    if obj_net.input_mode == "crop":
        return instance_crops(left, labels, K, batch_index, instance_id)
    return masked_triplets(left, labels, batch_index, instance_id)


def pseudo_motions(obj_net: ObjMotionNet, aug_left: torch.Tensor, labels: torch.Tensor,
                   K: torch.Tensor, T_ego: torch.Tensor, batch_index: torch.Tensor,
                   instance_id: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Each instance's own motion and its pseudo motion (camera t -> camera s).

    Args:
        obj_net: ObjMotion-net.
        aug_left: (B, 3, 3, H, W) left frames as the networks see them.
        labels: (B, 3, H, W) label maps.
        K: (B, 3, 3) intrinsics of those frames.
        T_ego: (B, 2, 4, 4) ego-motion camera t -> t-1, camera t -> t+1.
        batch_index, instance_id: (N,) instances.

    Returns:
        ``(own, pseudo)``, both (N, 2, 4, 4): ``own`` maps the instance's points at t to their
        positions at s, camera-t coordinates; ``pseudo = T_ego[s] @ own``.
    """
    ego = matrix_to_motion(T_ego[batch_index])
    x = objmotion_input(obj_net, aug_left, labels, K, batch_index, instance_id)
    own = motion_to_matrix(obj_net(x, ego))
    return own, pseudo_motion(T_ego[batch_index], own)
