"""Inference over a shard folder: native-size disparity and depth plus per-instance motions.

``preds.h5`` (the layout the evaluator reads), N triplets, M instance slots::

    key            (N,)            str      triplet key (frame t)
    size           (N, 2)          int32    native (H, W) of frame t
    disp           (N, Hmax, Wmax) float32  left disparity of frame t, native pixels (0-padded;
                                            crop to size)
    depth          (N, Hmax, Wmax) float32  metres (0-padded)
    K              (N, 3, 3)       float32  native intrinsics
    baseline       (N,)            float32  metres
    T_src_tgt      (N, 2, 4, 4)    float32  ego-motion used: camera t -> t-1, t -> t+1
    instances      (N, Hmax, Wmax) uint8    label map of frame t at native size (nearest)
    instance_class (N, M)          int16    class of id i+1; 0 = unused slot
    pseudo_motion  (N, M, 2, 4, 4) float32  T_src_tgt[s] @ obj_motion: instance points, camera t
                                            -> camera s (s = t-1, t+1); identity where unused
    obj_motion     (N, M, 2, 4, 4) float32  ObjMotion-net's output: the object's own motion in
                                            camera-t coordinates; identity where unused

File attributes: ``stage`` of the checkpoint and ``object_motion``: ``"ObjMotion-net"``, or
:data:`OBJECT_MOTION_NONE` for a depth-stage checkpoint, whose ObjMotion-net was never trained
(its zero-initialised output makes every instance motion the ego-motion).

The native size and intrinsics come from the shard's ``size_native``/``K_native`` (evaluation
splits). Where a shard does not know them, the shard's own size and ``K`` are used; the file
attribute ``size_source`` says which (``"native"``, ``"shard"`` or ``"mixed"``), and
(for ``"mixed"`` only) ``shard_size_keys`` lists, as JSON, the keys that used the shard size.
Depth-net's width-normalised disparity is turned into inverse depth at the shard size
(``disp * W / (fx * |baseline|)``), resized bilinearly to the native size, and written as
``depth = 1 / inv`` and disparity ``fx_native * |baseline| * inv`` (native pixels).

With ``post_process`` (``kitti-prep predict --post-process``; file attribute
``post_process``) Depth-net also sees the mirrored image and the two disparities are blended
by :func:`flip_average`, monodepth's post-processing (Godard et al. 2017, section 4.3): the
pixels at a left image's left border have no match in the right image, so the net's guess there
is replaced by the mirrored image's prediction, which sees them at its right border.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from kitti_prep.errors import ConfigError
from kitti_prep.geometry import resize_labels
from kitti_prep.train.instance_input import objmotion_input, select_instances
from kitti_prep.train.objmotion_net import matrix_to_motion, motion_to_matrix, pseudo_motion

OBJECT_MOTION_NONE = "none (a depth-stage checkpoint: instances move with the ego-motion)"
PRED_DATASETS = ("key", "size", "disp", "depth", "K", "baseline", "T_src_tgt", "instances",
                 "instance_class", "pseudo_motion", "obj_motion")


@dataclass
class PredictReport:
    """Summary of a :func:`predict` run.

    Attributes:
        out: the written file.
        n: triplets predicted.
        size_source: ``"native"``, ``"shard"`` or ``"mixed"``.
        instances: instances whose motion was predicted.
    """

    out: str
    n: int
    size_source: str
    instances: int


def _instance_slots(shards) -> int:
    from kitti_prep.shards.reader import ShardHandle, open_shard

    m = 0
    for entry in shards.manifest.shards:
        with open_shard(shards.folder / entry.file) as f:
            m = max(m, int(ShardHandle(f)["triplets/instance_class"].shape[1]))
    return m


class _Writer:
    """Appends prediction rows to resizable datasets (Hmax, Wmax grow as needed)."""

    def __init__(self, path: Path, m: int):
        import h5py

        self.tmp = path.with_name(path.name + ".tmp")
        self.path = path
        self.f = h5py.File(self.tmp, "w", libver=("v110", "latest"))
        self.m = m
        self.n = 0
        f = self.f

        def make(name, shape, dtype, chunks=None):
            f.create_dataset(name, (0,) + shape, dtype=dtype, maxshape=(None,) * (1 + len(shape)),
                             chunks=chunks or (1,) + tuple(max(1, s) for s in shape),
                             **({"compression": "gzip", "compression_opts": 1}
                                if len(shape) >= 2 else {}))

        make("key", (), h5py.string_dtype("utf-8"), chunks=(256,))
        make("size", (2,), "int32", chunks=(256, 2))
        for name, dt in (("disp", "float32"), ("depth", "float32"), ("instances", "uint8")):
            make(name, (0, 0), dt, chunks=(1, 128, 128))
        make("K", (3, 3), "float32")
        make("baseline", (), "float32", chunks=(256,))
        make("T_src_tgt", (2, 4, 4), "float32")
        make("instance_class", (m,), "int16")
        make("pseudo_motion", (m, 2, 4, 4), "float32")
        make("obj_motion", (m, 2, 4, 4), "float32")

    def add(self, row: dict) -> None:
        i = self.n
        h, w = row["size"]
        for name, ds in self.f.items():
            shape = list(ds.shape)
            shape[0] = i + 1
            if name in ("disp", "depth", "instances"):
                shape[1], shape[2] = max(shape[1], h), max(shape[2], w)
            if tuple(shape) != ds.shape:
                ds.resize(tuple(shape))
        for name in ("disp", "depth", "instances"):
            ds = self.f[name]
            full = np.zeros(ds.shape[1:], ds.dtype)
            full[:h, :w] = row[name]
            ds[i] = full
        for name in ("key", "size", "K", "baseline", "T_src_tgt", "instance_class",
                     "pseudo_motion", "obj_motion"):
            self.f[name][i] = row[name]
        self.n += 1

    def close(self, attrs: dict) -> None:
        for k, v in attrs.items():
            self.f.attrs[k] = v
        self.f.close()
        os.replace(self.tmp, self.path)

    def abort(self) -> None:
        self.f.close()
        self.tmp.unlink(missing_ok=True)


FLIP_BORDER = 0.05
"""Width (fraction of the image) of the border band of :func:`flip_average` that takes one
prediction alone; a ramp of the same width joins it to the average (monodepth's values)."""


def flip_average(disp: torch.Tensor, disp_of_mirror: torch.Tensor) -> torch.Tensor:
    """Blend a disparity map with the prediction for the mirrored image (monodepth's
    post-processing).

    Args:
        disp: ``(B, 1, H, W)`` disparity predicted for the image.
        disp_of_mirror: ``(B, 1, H, W)`` disparity predicted for the horizontally mirrored
            image, in the mirrored image's columns (same units as ``disp``).

    Returns:
        ``(B, 1, H, W)``: the mean of ``disp`` and the mirrored-back ``disp_of_mirror``, except
        in the leftmost :data:`FLIP_BORDER` of the columns, where the mirrored-back prediction
        is used alone, and in the rightmost, where ``disp`` is (each joined to the mean by a
        linear ramp of the same width). A map whose mirrored-back twin equals it is returned
        unchanged.
    """
    if disp.shape != disp_of_mirror.shape or disp.dim() != 4:
        raise ValueError(f"disp and disp_of_mirror must be two (B, 1, H, W) tensors of one "
                         f"shape, got {tuple(disp.shape)} and {tuple(disp_of_mirror.shape)}")
    w = disp.shape[-1]
    x = torch.linspace(0.0, 1.0, w, dtype=disp.dtype, device=disp.device)
    left = 1.0 - torch.clamp((x - FLIP_BORDER) / FLIP_BORDER, 0.0, 1.0)  # 1 at the left border
    right = left.flip(0)
    back = disp_of_mirror.flip(-1)
    return right * disp + left * back + (1.0 - left - right) * 0.5 * (disp + back)


@torch.no_grad()
def predict_sample(sample: dict, depth_net, obj_net, m: int, device="cpu",
                   post_process: bool = False) -> dict:
    """Predict one shard sample (a :class:`~kitti_prep.shards.ShardDataset` dict).

    Args:
        sample: the numpy sample dict.
        depth_net, obj_net: networks in eval mode.
        m: instance slots of the output row.
        device: torch device.
        post_process: blend with the prediction for the mirrored image (:func:`flip_average`).

    Returns:
        One row of ``preds.h5`` (numpy arrays at native size), plus ``native`` (bool: whether
        the native size was known).
    """
    left = torch.from_numpy(np.ascontiguousarray(sample["left"])).to(device)
    left = left.permute(0, 3, 1, 2).float()[None] / 255.0  # (1, 3, 3, H, W)
    H, W = left.shape[-2:]
    disp_frac = depth_net(left[:, 1])[0][:, :1]  # (1, 1, H, W) left map, fraction of the width
    if post_process:
        disp_frac = flip_average(disp_frac, depth_net(left[:, 1].flip(-1))[0][:, :1])
    native = "size_native" in sample and "K_native" in sample
    if native:
        h, w = (int(v) for v in sample["size_native"])
        K = np.asarray(sample["K_native"], np.float32)
    else:
        h, w = H, W
        K = np.asarray(sample["K"], np.float32)
    baseline = np.float32(sample["baseline"])
    fxb_shard = float(sample["K"][0][0]) * abs(float(baseline))
    inv_n = F.interpolate(disp_frac * W / fxb_shard, size=(h, w), mode="bilinear",
                          align_corners=False)[0, 0]  # inverse depth, 1/m
    depth = (1.0 / inv_n).cpu().numpy().astype(np.float32)
    disp = (K[0, 0] * abs(float(baseline)) * inv_n).cpu().numpy().astype(np.float32)
    labels = torch.from_numpy(np.asarray(sample["instances"])).to(device).long()[None]
    classes_in = np.asarray(sample["instance_class"], np.int64)
    classes_t = torch.zeros(1, max(m, len(classes_in)), dtype=torch.long, device=device)
    classes_t[0, :len(classes_in)] = torch.from_numpy(classes_in)
    classes_t = classes_t[:, :m]
    T = np.asarray(sample["T_src_tgt"], np.float32)
    pseudo = np.tile(np.eye(4, dtype=np.float32), (m, 2, 1, 1))
    obj = pseudo.copy()
    cls_out = np.zeros(m, np.int16)
    bi, ii = select_instances(labels[:, 1], classes_t, limit=m)
    if len(bi):
        T_t = torch.from_numpy(T).to(device)[None].expand(len(bi), 2, 4, 4)
        K_shard = torch.from_numpy(np.asarray(sample["K"], np.float32)).to(device)[None]
        x = objmotion_input(obj_net, left, labels, K_shard, bi, ii)
        O = motion_to_matrix(obj_net(x, matrix_to_motion(T_t)))  # (N, 2, 4, 4)
        P = pseudo_motion(T_t, O)
        for n, i in enumerate(ii.tolist()):
            pseudo[i - 1] = P[n].cpu().numpy()
            obj[i - 1] = O[n].cpu().numpy()
            cls_out[i - 1] = int(classes_in[i - 1])
    inst = resize_labels(np.asarray(sample["instances"][1]), (h, w))
    return {"key": sample["key"], "size": np.array([h, w], np.int32), "disp": disp,
            "depth": depth, "K": K, "baseline": baseline, "T_src_tgt": T, "instances": inst,
            "instance_class": cls_out, "pseudo_motion": pseudo, "obj_motion": obj,
            "native": native, "n_instances": len(bi)}


def predict(checkpoint: str | os.PathLike, shards: str | os.PathLike, out: str | os.PathLike, *,
            subset: str | None = None, device: str = "cpu", post_process: bool = False,
            quiet: bool = False) -> PredictReport:
    """Run a checkpoint over a shard folder and write ``preds.h5`` (module docstring).

    Args:
        checkpoint: a checkpoint of :func:`kitti_prep.train.train`.
        shards: a build's output folder.
        out: the ``.h5`` file to write (via a temporary name, renamed when complete).
        subset: None (every triplet), ``"train"`` or ``"val"``.
        device: ``"cpu"`` or ``"cuda"``.
        post_process: blend each disparity with the mirrored image's (:func:`flip_average`;
            twice Depth-net's work).
        quiet: no progress bar.

    Returns:
        A :class:`PredictReport`.

    Raises:
        ConfigError: an empty shard folder or an unavailable device; CheckpointError or
        ShardError: unreadable inputs.
    """
    from tqdm import tqdm

    from kitti_prep.shards import ShardDataset
    from kitti_prep.train.loop import load_networks

    if device not in ("cpu", "cuda") or (device == "cuda" and not torch.cuda.is_available()):
        raise ConfigError(f"device {device!r} is not available; use --device cpu")
    depth_net, obj_net, ckpt = load_networks(checkpoint, device)
    ds = ShardDataset(shards, subset=subset)
    if len(ds) == 0:
        raise ConfigError(f"no triplets in {shards}" + (f" (subset {subset})" if subset else ""))
    m = _instance_slots(ds)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    writer = _Writer(out, m)
    shard_keys: list[str] = []
    n_inst = 0
    try:
        for sample in tqdm(ds, total=len(ds), disable=quiet, unit="triplet", desc="predict"):
            row = predict_sample(sample, depth_net, obj_net, m, device, post_process)
            if not row["native"]:
                shard_keys.append(row["key"])
            n_inst += row["n_instances"]
            writer.add(row)
    except BaseException:
        writer.abort()
        raise
    finally:
        ds.close()
    source = "shard" if len(shard_keys) == len(ds) else ("mixed" if shard_keys else "native")
    attrs = {"size_source": source, "checkpoint": str(checkpoint), "shards": str(shards),
             "stage": str(ckpt.get("stage", "")), "post_process": bool(post_process),
             "object_motion": OBJECT_MOTION_NONE if ckpt.get("stage") == "depth"
             else "ObjMotion-net"}
    if source == "mixed":
        attrs["shard_size_keys"] = json.dumps(shard_keys)
    writer.close(attrs)
    return PredictReport(out=str(out), n=len(ds), size_source=source, instances=n_inst)
