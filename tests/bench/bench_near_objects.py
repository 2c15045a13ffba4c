"""How often synthetic frames hold objects close to the camera: the training drives against
the evaluation scenes of ``bench_learning.py``. Prints JSON.

Run on trees that exist (``bench_learning.py``'s ``raw_tree`` and ``flow_tree``)::

    .venv/bin/python tests/bench/bench_near_objects.py --tree DIR/raw_tree --tree DIR/flow_tree

or on trees it synthesises first (``SPLIT:DRIVES:FRAMES:SEED``, rendered at 96x320, whose
ground truth has the same geometry as at 375x1242 at a fraction of the cost)::

    .venv/bin/python tests/bench/bench_near_objects.py --synth raw:96:4:7 --synth raw:48:12:7 \\
        --synth flow2015:96:3:7 --work /tmp/near_objects

Per tree, over the frames a trainer or the evaluation uses (raw: the middle frame of every
triplet; flow2015: frame 10 of each training scene), from the synthesiser's exact depth and
object ids (``synth_gt/``): the mean share of the pixels (with depth < 80 m) that are objects
nearer than ``--near`` metres, its standard error, and the fraction of frames where that share
exceeds 10 % and 20 %. A world lasts as long as its frames plus a second and times its events
(the ego stopping behind a car, cars pulling out or crossing) within it, so the length of a
drive changes what its frames show.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def frames_used(split: str, frames: tuple[int, ...]) -> list[int]:
    """Frames of a sequence that the evaluation scores (flow2015: frame 10) or a trainer takes
    as a triplet's middle frame (the others)."""
    return [10] if split == "flow2015" else list(frames[1:-1])


def near_shares(tree: Path, near_m: float) -> dict:
    """The near-object statistics of one synthetic tree (see the module doc)."""
    from kitti_prep.synth.groundtruth import GT_DIR, SequenceGT

    splits = [p for p in (tree / GT_DIR).iterdir() if p.is_dir()]
    if len(splits) != 1:
        raise SystemExit(f"{tree / GT_DIR}: expected the ground truth of one split, found "
                         f"{[p.name for p in splits]}")
    split = splits[0].name
    shares = []
    for seq in sorted(p for p in splits[0].iterdir() if p.is_dir()):
        if seq.name.startswith("testing"):
            continue  # scenes without official GT, never scored
        gt = SequenceGT(seq)
        for f in frames_used(split, gt.frames):
            depth, objects = gt.depth(f), gt.object_ids(f) > 0
            valid = np.isfinite(depth) & (depth < 80.0)
            shares.append(float((objects & valid & (depth < near_m)).sum() / max(valid.sum(), 1)))
    s = np.array(shares)
    return {"tree": str(tree), "split": split, "frames": int(s.size),
            "near_share": round(float(s.mean()), 4),
            "near_share_sem": round(float(s.std() / np.sqrt(max(s.size, 1))), 4),
            "frames_over_10pct": round(float((s > 0.10).mean()), 3),
            "frames_over_20pct": round(float((s > 0.20).mean()), 3)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tree", action="append", default=[], help="a synthetic tree")
    ap.add_argument("--synth", action="append", default=[], metavar="SPLIT:DRIVES:FRAMES:SEED",
                    help="synthesise such a tree under --work first")
    ap.add_argument("--work", default="/tmp/kitti_prep_near_objects")
    ap.add_argument("--near", type=float, default=4.0, help="metres (default 4)")
    ap.add_argument("--workers", type=int, default=2, help="synth processes")
    args = ap.parse_args(argv)
    trees = [Path(t) for t in args.tree]
    for spec in args.synth:
        from kitti_prep.synth import generate

        split, drives, frames, seed = spec.split(":")
        out = Path(args.work) / spec.replace(":", "_")
        kwargs = {"testing": 0} if split == "flow2015" else {}
        generate(split, out, seed=int(seed), sequences=int(drives), frames=int(frames),
                 size=(96, 320), workers=args.workers, overwrite=True, **kwargs)
        trees.append(out)
    print(json.dumps([near_shares(t, args.near) for t in trees], indent=1))
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    sys.exit(main())
