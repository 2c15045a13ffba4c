"""``bench_near_objects.py`` counts the frames a trainer or the evaluation uses, and its shares
are those of the synthesiser's exact depth and object ids."""

from pathlib import Path

import numpy as np
import pytest

from kitti_prep.synth import generate
from kitti_prep.synth.groundtruth import SequenceGT


@pytest.fixture()
def bench(load_bench):
    return load_bench("bench_near_objects")

def _share(seq: Path, frame: int, near: float) -> float:
    gt = SequenceGT(seq)
    depth, objects = gt.depth(frame), gt.object_ids(frame) > 0
    valid = np.isfinite(depth) & (depth < 80.0)
    return float((objects & valid & (depth < near)).sum() / valid.sum())


@pytest.mark.parametrize("split, frames, used", [("raw", 5, [1, 2, 3]), ("flow2015", 3, [10])])
def test_near_shares_counts_the_used_frames_of_the_ground_truth(tmp_path, bench, split, frames,
                                                                used):
    generate(split, tmp_path, seed=4, sequences=2, frames=frames, size=(48, 160))
    out = bench.near_shares(tmp_path, near_m=15.0)
    seqs = sorted(p for p in (tmp_path / "synth_gt" / split).iterdir()
                  if p.is_dir() and not p.name.startswith("testing"))
    shares = [_share(seq, f, 15.0) for seq in seqs for f in used]
    assert out["split"] == split and out["frames"] == len(shares) == 2 * len(used)
    assert out["near_share"] == round(float(np.mean(shares)), 4)
    assert out["frames_over_10pct"] == round(float(np.mean(np.array(shares) > 0.1)), 3)


def test_near_shares_refuses_a_tree_of_several_splits(tmp_path, bench):
    for split in ("raw", "odometry"):
        (tmp_path / "synth_gt" / split).mkdir(parents=True)
    with pytest.raises(SystemExit, match="expected the ground truth of one split"):
        bench.near_shares(tmp_path, near_m=4.0)
