"""Where a Depth-net checkpoint gets vehicles wrong, against the synthesiser's exact depth. Prints JSON.

Run on a build of synthetic data (``bench_learning.py``'s working folder holds both kinds)::

    # the training frames the checkpoint learnt from (every 7th triplet)
    .venv/bin/python tests/bench/bench_vehicle_depth.py --checkpoint DIR/depth/checkpoint-4500.pt \\
        --shards DIR/raw_shards --root DIR/raw_tree --split raw --every 7
    # the evaluation scenes it never saw
    .venv/bin/python tests/bench/bench_vehicle_depth.py --checkpoint DIR/depth/checkpoint-4500.pt \\
        --shards DIR/flow_shards --root DIR/flow_tree --split flow2015

For frame t of each scored triplet, the checkpoint's depth (``predict``'s, brought to the native
size by resizing its inverse bilinearly) is compared with the exact depth of ``synth_gt`` on three
groups of pixels: moving vehicles (the rigid cars, buses and trucks that move: the devkit's
``fg`` on the evaluation scenes), parked vehicles, and the rest. Per group: D1 (the devkit's rule,
> 3 px and > 5 % of the disparity) and abs rel; per vehicle group also D1 of the interior (the
mask eroded by a 9x9 square) and of the border (the rest of the mask), D1 of the pixels nearer
than 10 m, the share of outliers predicted too far (disparity too small), and the 10th / 50th /
90th percentile over frames of the median ratio of predicted to exact disparity.

The same numbers on training frames and on unseen scenes separate what the loss does not fit
from what does not generalise.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

VEHICLES = (3, 6, 8)
"""COCO ids of the rigid classes scored as vehicles (car, bus, truck)."""
GROUPS = ("moving", "parked", "rest")
NEAR_M = 10.0
ERODE_PX = 9


def score_frame(pred: np.ndarray, depth: np.ndarray, moving: np.ndarray, parked: np.ndarray,
                fx_baseline: float) -> dict:
    """Outlier counts of one frame.

    Args:
        pred, depth: (H, W) float depth in metres, predicted and exact (``inf`` or <= 0: no
            ground truth; beyond 80 m is not scored).
        moving, parked: (H, W) bool masks of the moving and the parked vehicles.
        fx_baseline: ``fx * baseline`` of the native image (pixels x metres): disparity = this
            / depth.

    Returns:
        ``{group: counts}`` for :data:`GROUPS`; each holds ``pixels``, ``bad``, ``abs_rel_sum``,
        and the vehicle groups also ``inner``/``inner_bad``, ``border``/``border_bad``,
        ``near``/``near_bad``, ``too_far``, ``too_near`` and ``ratio`` (the frame's median
        predicted / exact disparity, or None without pixels).
    """
    import cv2

    valid = np.isfinite(depth) & (depth > 0) & (depth < 80)
    d_gt = fx_baseline / np.where(valid, depth, 1.0)
    d_pred = fx_baseline / np.maximum(pred, 1e-3)
    err = np.abs(d_pred - d_gt)
    bad = (err > 3) & (err > 0.05 * d_gt)
    rel = np.where(valid, np.abs(pred - np.where(valid, depth, 0.0)), 0.0) / np.where(valid, depth, 1.0)
    out = {}
    for name, mask in (("moving", moving), ("parked", parked), ("rest", ~(moving | parked))):
        m = mask & valid
        c = {"pixels": int(m.sum()), "bad": int(bad[m].sum()), "abs_rel_sum": float(rel[m].sum())}
        if name != "rest":
            inner = cv2.erode(mask.astype(np.uint8), np.ones((ERODE_PX, ERODE_PX), np.uint8))
            inner = inner.astype(bool) & m
            border, near = m & ~inner, m & (depth < NEAR_M)
            c |= {"inner": int(inner.sum()), "inner_bad": int(bad[inner].sum()),
                  "border": int(border.sum()), "border_bad": int(bad[border].sum()),
                  "near": int(near.sum()), "near_bad": int(bad[near].sum()),
                  "too_far": int((bad & m & (d_pred < d_gt)).sum()),
                  "too_near": int((bad & m & (d_pred > d_gt)).sum()),
                  "ratio": float(np.median(d_pred[m] / d_gt[m])) if m.any() else None}
        out[name] = c
    return out


def summarise(frames: list[dict]) -> dict:
    """The groups' figures over :func:`score_frame` results (module docstring)."""

    def pct(a: int, n: int) -> float | None:
        return round(100.0 * a / n, 2) if n else None

    out = {}
    for name in GROUPS:
        rows = [f[name] for f in frames]
        total = {k: sum(r[k] for r in rows) for k in rows[0] if k != "ratio"} if rows else {}
        n = total.get("pixels", 0)
        g = {"pixels": n, "D1": pct(total.get("bad", 0), n),
             "abs_rel": round(total["abs_rel_sum"] / n, 4) if n else None}
        if name != "rest" and rows:
            ratios = [r["ratio"] for r in rows if r["ratio"] is not None]
            g |= {"inner_D1": pct(total["inner_bad"], total["inner"]),
                  "border_D1": pct(total["border_bad"], total["border"]),
                  f"nearer_{NEAR_M:g}m_D1": pct(total["near_bad"], total["near"]),
                  "too_far_share": (round(total["too_far"] / (total["too_far"] + total["too_near"]), 3)
                                    if total["too_far"] + total["too_near"] else None),
                  "disparity_ratio_p10_p50_p90": ([round(float(np.percentile(ratios, q)), 3)
                                                   for q in (10, 50, 90)] if ratios else None)}
        out[name] = g
    return out


def _key(sample: dict) -> tuple[str, int]:
    key = sample["key"]
    key = key.decode() if isinstance(key, bytes) else str(key)
    sequence, frame = key.rsplit("/", 1)
    return sequence, int(frame)


def run(checkpoint: Path, shards: Path, root: Path, split: str, every: int) -> dict:
    """Score frame t of every ``every``-th triplet of ``shards`` (module docstring)."""
    import cv2
    import torch

    from kitti_prep.shards import ShardDataset
    from kitti_prep.synth.groundtruth import load_ground_truth
    from kitti_prep.train.loop import load_networks
    from kitti_prep.train.predict import predict_sample

    depth_net, obj_net, *_ = load_networks(checkpoint)
    depth_net.eval()
    sequences, frames = {}, []
    with ShardDataset(shards) as ds, torch.no_grad():
        for i in range(0, len(ds), every):
            sample = ds[i]
            sequence, frame = _key(sample)
            if sequence not in sequences:
                sequences[sequence] = load_ground_truth(root, split, sequence)
            gt = sequences[sequence]
            depth = gt.depth(frame)
            pred = predict_sample(sample, depth_net, obj_net, 1)["depth"]
            pred = pred[0] if pred.ndim == 3 else pred
            if pred.shape != depth.shape:
                inv = (1.0 / np.maximum(pred, 1e-3)).astype(np.float32)
                inv = cv2.resize(inv, depth.shape[::-1], interpolation=cv2.INTER_LINEAR)
                pred = 1.0 / np.maximum(inv, 1e-6)
            objects = gt.object_ids(frame)
            kinds = {True: [], False: []}
            for o in gt.meta["objects"]:
                if o["rigid"] and o["category"] in VEHICLES:
                    kinds[bool(o["moving"])].append(o["id"])
            frames.append(score_frame(pred, depth, np.isin(objects, kinds[True]),
                                      np.isin(objects, kinds[False]),
                                      float(gt.K[0, 0]) * gt.baseline))
    return {"checkpoint": str(checkpoint), "shards": str(shards), "split": split,
            "frames": len(frames), **summarise(frames)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", type=Path, required=True)
    ap.add_argument("--shards", type=Path, required=True, help="a build of the synthetic tree")
    ap.add_argument("--root", type=Path, required=True, help="the synthetic tree (with synth_gt/)")
    ap.add_argument("--split", default="raw", choices=("raw", "flow2015"),
                    help="the synth_gt split of --root")
    ap.add_argument("--every", type=int, default=1, help="score every N-th triplet")
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    a = ap.parse_args(argv)
    if a.every < 1:
        ap.error(f"--every must be >= 1, got {a.every}")
    os.environ.setdefault("OMP_NUM_THREADS", str(a.threads))
    import torch

    torch.set_num_threads(a.threads)
    print(json.dumps(run(a.checkpoint, a.shards, a.root, a.split, a.every)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
