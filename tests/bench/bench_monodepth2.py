"""Benchmark the monodepth2 adapter through torch's DataLoader at 192x640; print JSON.

Run: ``.venv/bin/python tests/bench/bench_monodepth2.py [--frames 34] [--samples 600] [--batch 12]``

Data: the synthetic generator writes a ``raw`` drive at 192x640 and ``kitti_prep.build.build``
turns it into shards with the raw pipeline's defaults; ``kitti-prep export --format monodepth2``
writes its split lines (both cameras). The dataset is
:class:`kitti_prep.adapters.monodepth2.KittiPrepMonoDataset` as monodepth2's trainer creates it
for training: frame_idxs ``[0, -1, 1, "s"]`` (three frames + stereo), 4 scales,
``is_train=True`` (colour jitter and flip each with probability 1/2), monodepth2's default batch
size of 12.

Figures:
- ``samples_per_s``: wall clock through ``DataLoader(shuffle via a random sampler, batch,
  num_workers=W)`` for W = 0 and 2, one long epoch (workers start once), after two warm-up
  batches. The machine's cores are shared: the load average is printed beside it.
- ``cpu_ms_per_sample``: CPU time of this process per item with no workers.
- ``in_memory_samples_per_s``: the same DataLoader over items of the same keys, shapes and
  dtypes held in memory (each item a copy): the DataLoader's own transfer ceiling for this
  sample dict on this machine (worker -> shared memory -> main process), whatever the dataset.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import torch  # noqa: E402
from torch.utils.data import Dataset  # noqa: E402

from bench_loading import cpu_per_sample  # noqa: E402  (this folder: run as a script)
from bench_loading import throughput as loading_throughput  # noqa: E402

SIZE = (192, 640)
FRAME_IDS = [0, -1, 1, "s"]


def throughput(ds, workers: int, samples: int, batch: int) -> float:
    """bench_loading's throughput, counting monodepth2's batches by their colour tensor."""
    return loading_throughput(ds, workers, samples, batch, count=lambda b: b[("color", 0, 0)].shape[0])


class InMemory(Dataset):
    """A few adapter items kept in memory; each access returns copies (the transfer ceiling)."""

    def __init__(self, ds, n: int = 4):
        self.items = [ds[i] for i in range(n)]

    def __len__(self):
        return 10 ** 6

    def __getitem__(self, i):
        return {k: v.clone() for k, v in self.items[i % len(self.items)].items()}



def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=34)
    ap.add_argument("--samples", type=int, default=600)
    ap.add_argument("--batch", type=int, default=12)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    from kitti_prep.adapters.monodepth2 import KittiPrepMonoDataset, read_split
    from kitti_prep.build import build
    from kitti_prep.config import load_pipeline
    from kitti_prep.export import export
    from kitti_prep.synth import generate

    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        generate("raw", tmp / "root", sequences=1, frames=args.frames, size=SIZE)
        build(load_pipeline("raw"), tmp / "root", tmp / "shards", masks=tmp / "root" / "masks.json",
              progress=False)
        export(tmp / "shards", tmp / "split", "monodepth2")
        lines = read_split(tmp / "split" / "train_files.txt") + read_split(tmp / "split" / "val_files.txt")
        ds = KittiPrepMonoDataset(tmp / "shards", lines, SIZE[0], SIZE[1], FRAME_IDS, 4, is_train=True)
        item = ds[0]
        result = {
            "lines": len(lines),
            "image_size": list(SIZE),
            "frame_idxs": [str(f) for f in FRAME_IDS],
            "num_scales": 4,
            "batch_size": args.batch,
            "mb_per_sample": round(sum(v.numel() * v.element_size() for v in item.values()) / 1e6, 2),
            "cpu_ms_per_sample": round(cpu_per_sample(ds, 100), 2),
            "samples_per_s": {f"workers_{w}": round(throughput(ds, w, args.samples, args.batch), 1)
                              for w in (0, 2)},
            "in_memory_samples_per_s": {
                f"workers_{w}": round(throughput(InMemory(ds), w, args.samples, args.batch), 1)
                for w in (0, 2)},
        }
    result["target"] = {"samples_per_s_2_workers": 200,
                        "met": result["samples_per_s"]["workers_2"] >= 200}
    result["load_average_before_after"] = [round(load_before[0], 2), round(os.getloadavg()[0], 2)]
    result["cpus"] = os.cpu_count()
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
