"""How far is the target that ``L_gc`` teaches from the true object motion? Prints JSON.

Run on the data of a learning benchmark (``tests/bench/bench_learning.py --work DIR``) with
one of its depth checkpoints::

    .venv/bin/python tests/bench/bench_gc_target.py --work DIR --checkpoint DIR/depth/checkpoint-4500.pt

``L_gc`` (Eq. 5) pulls each instance's pseudo motion ``[R|t]`` towards ``R c_t + t = c_s``,
where ``c_t``, ``c_s`` are centres of the instance's 3D points at t and at s (t-1, t+1). With
the true rotation, the translation it teaches is ``t* = c_s - R c_t``; this script measures
``|t* - t_true|_1`` (metres, summed over x, y, z) per instance and direction on the benchmark's
training triplets (its ``raw`` shards, no flip, no colour jitter), for:

- ``depth``: Depth-net's depth (the checkpoint) or the synthesiser's exact depth (``exact``);
- ``masks``: the shards' noisy instance masks (what training sees) or the exact object maps
  (``clean``; exact depth only);
- ``centre``: the mean of the points (the paper's) or their coordinate-wise median
  (``--gc-centre median`` of ``kitti-prep train``).

``t_true`` and the rotation are the synthesiser's pseudo motion of the GT object that covers
most of the instance's pixels at t. ``parked`` repeats the figures for objects that do not
move (own motion < 1 cm). Exact depth and object maps are resized to the shards' size by the
nearest pixel.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402


def centre(points: np.ndarray, kind: str) -> np.ndarray:
    """(N, 3) points -> (3,) mean or coordinate-wise median."""
    return points.mean(0) if kind == "mean" else np.median(points, 0)


def target_errors(dataset, depth_net, gt_root: Path, samples: int) -> dict[str, list[float]]:
    """Per instance and direction, ``|t* - t_true|_1`` for each variant (plus own motion)."""
    import cv2
    import torch
    from torch.utils.data import default_collate

    from kitti_prep.geometry import backproject
    from kitti_prep.synth.groundtruth import SequenceGT
    from kitti_prep.train.data import to_float_images
    from kitti_prep.train.depth_pass import run_depth_net

    out: dict[str, list[float]] = {"own_motion_m": []}
    step = max(1, len(dataset) // samples)
    for i in range(0, len(dataset), step):
        s = dataset[i]
        drive, frame = s["key"].split("/")
        t = int(frame)
        gt = SequenceGT(gt_root / drive)
        batch = default_collate([s])
        left, _ = to_float_images(batch, "cpu")
        with torch.no_grad():
            dp = run_depth_net(depth_net, left, batch["K"], batch["baseline"], batch["width"],
                               [0, 1, 2], True)
        K = s["K"].numpy().astype(np.float64)
        h, w = s["instances"].shape[1:]

        def nearest(a):
            return cv2.resize(a, (w, h), interpolation=cv2.INTER_NEAREST)

        depth = {"net": [dp.of_frame(k)[0, 0].numpy().astype(np.float64) for k in range(3)],
                 "exact": [nearest(gt.depth(t - 1 + k)) for k in range(3)]}
        objects = [nearest(gt.object_ids(t - 1 + k).astype(np.int32)) for k in range(3)]
        labels = s["instances"].numpy()
        for lab in np.unique(labels[1]):
            if lab == 0 or int(s["instance_class"][lab - 1]) == 0:
                continue
            ids, counts = np.unique(objects[1][labels[1] == lab], return_counts=True)
            obj = int(ids[np.argmax(counts)])
            if obj <= 0:
                continue
            for src in (0, 2):
                masks = {"noisy": (labels[1] == lab, labels[src] == lab),
                         "clean": (objects[1] == obj, objects[src] == obj)}
                if min(m.sum() for m in masks["noisy"]) < 10:
                    continue
                P = gt.pseudo_motion(obj, t, t - 1 + src)
                out["own_motion_m"].append(
                    float(np.linalg.norm(gt.T_obj(obj, t, t - 1 + src)[:3, 3])))
                for dname, mname in (("net", "noisy"), ("exact", "noisy"), ("exact", "clean")):
                    m_t, m_s = masks[mname]
                    X_t = backproject(K, depth[dname][1])[m_t]
                    X_s = backproject(K, depth[dname][src])[m_s]
                    X_t = X_t[np.isfinite(X_t).all(1)]
                    X_s = X_s[np.isfinite(X_s).all(1)]
                    for kind in ("mean", "median"):
                        t_star = centre(X_s, kind) - P[:3, :3] @ centre(X_t, kind)
                        key = f"depth={dname} masks={mname} centre={kind}"
                        out.setdefault(key, []).append(float(np.abs(t_star - P[:3, 3]).sum()))
    return out


def summary(errors: dict[str, list[float]]) -> dict:
    """Median and mean of each variant, over all instances and over the parked ones."""
    own = np.asarray(errors["own_motion_m"])
    parked = own < 0.01
    rows = {}
    for key, vals in errors.items():
        if key == "own_motion_m":
            continue
        v = np.asarray(vals)
        rows[key] = {"median_m": round(float(np.median(v)), 3), "mean_m": round(float(v.mean()), 3),
                     "parked_median_m": round(float(np.median(v[parked])), 3) if parked.any()
                     else None}
    return {"instances": int(len(own)), "parked": int(parked.sum()), "errors": rows}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", required=True, help="a bench_learning.py working folder")
    ap.add_argument("--checkpoint", required=True, help="a Depth-net checkpoint")
    ap.add_argument("--samples", type=int, default=60, help="training triplets measured")
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    from kitti_prep.train import TripletDataset
    from kitti_prep.train.loop import load_networks

    work = Path(args.work)
    data = TripletDataset(work / "raw_shards", flip="none", color_aug=False, crop=None, seed=0)
    depth_net, _, _ = load_networks(args.checkpoint)
    errors = target_errors(data, depth_net, work / "raw_tree" / "synth_gt" / "raw", args.samples)
    print(json.dumps({"checkpoint": str(args.checkpoint), **summary(errors)}, indent=1))
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    sys.exit(main())
