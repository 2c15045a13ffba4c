"""Benchmark the monodepth2 adapter through torch's DataLoader at 192x640; print JSON.

Run: ``.venv/bin/python tests/bench/bench_monodepth2.py [--frames 34] [--samples 240] [--batch 12]``

Data: the synthetic generator writes a ``raw`` drive at 192x640 and ``kitti_prep.build``
turns it into shards with the raw pipeline's defaults; ``kitti-prep export --format monodepth2``
writes its split lines (both cameras). The dataset is
:class:`kitti_prep.adapters.monodepth2.KittiPrepMonoDataset` as monodepth2's trainer creates it
for training: frame_idxs ``[0, -1, 1, "s"]`` (three frames + stereo), 4 scales,
``is_train=True`` (colour jitter and flip each with probability 1/2), monodepth2's default batch
size of 12, torch's default collate (as monodepth2's ``DataLoader``).

Figures (each with the load average, 1 min, before and after it: the cores are shared):
- ``cpu_ms_per_sample``: CPU time of ``dataset[i]`` in this process (no DataLoader).
- ``collate_ms_per_sample_in_worker``: CPU time of torch's default collate inside a DataLoader
  worker, per item. In a worker it stacks each key of the batch into a new shared-memory tensor,
  so every item's ~16 MB are written into freshly mapped pages (one page fault per 4 KiB).
- ``samples_per_s``: wall clock through ``DataLoader(random sampler, batch, num_workers=W)`` for
  W = 0 and 2, one long epoch (workers start once), after two warm-up batches; beside it the CPU
  time per item (user + system, and system alone) of the main process and of the workers
  over the whole epoch.
- ``ready_items_samples_per_s``: the same DataLoader over a dataset that returns one item already
  made (no work at all): the ceiling of any dataset with this sample dict on this machine.
- ``collate_bound_samples_per_s``: ``2 cores * 1000 / collate_ms_per_sample_in_worker``, what two
  workers could reach on two idle cores if the dataset and the main process cost nothing.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import resource  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import torch  # noqa: E402
from torch.utils.data import DataLoader, Dataset, RandomSampler, default_collate  # noqa: E402

SIZE = (192, 640)
FRAME_IDS = [0, -1, 1, "s"]
WHO = (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)  # main process, joined workers


def throughput(ds, workers: int, samples: int, batch: int) -> dict:
    """Items per second after two warm-up batches, and the CPU per item of the whole run."""
    g = torch.Generator().manual_seed(0)
    sampler = RandomSampler(ds, replacement=True, num_samples=samples + 2 * batch, generator=g)
    loader = DataLoader(ds, batch_size=batch, sampler=sampler, num_workers=workers, drop_last=True)
    cpu0 = [_cpu_s(w) for w in WHO]
    seen, t0 = 0, None
    for j, b in enumerate(loader):
        if j == 1:
            t0 = time.perf_counter()
        elif j > 1:
            seen += b[("color", 0, 0)].shape[0]
    rate = seen / (time.perf_counter() - t0)
    del loader, b  # the workers are joined once the epoch ends: their CPU time is then counted
    n = samples + 2 * batch
    (main, main_sys), (workers, workers_sys) = (
        [(b - a) / n * 1e3 for a, b in zip(c, _cpu_s(w))] for w, c in zip(WHO, cpu0))
    return {"samples_per_s": rate, "main_cpu_ms_per_item": main, "main_sys_ms_per_item": main_sys,
            "workers_cpu_ms_per_item": workers, "workers_sys_ms_per_item": workers_sys}


def _cpu_s(who) -> tuple[float, float]:
    """(user + system, system) CPU seconds so far of this process or of its joined children."""
    r = resource.getrusage(who)
    return r.ru_utime + r.ru_stime, r.ru_stime


class Ready(Dataset):
    """One item made once and returned as is: DataLoader and collate cost only."""

    def __init__(self, ds):
        self.item = ds[0]

    def __len__(self):
        return 10 ** 6

    def __getitem__(self, i):
        return self.item


def cpu_per_sample(ds, samples: int) -> float:
    for i in range(4):
        ds[i % len(ds)]
    t = time.process_time()
    for i in range(samples):
        ds[i % len(ds)]
    return (time.process_time() - t) / samples * 1e3


def _timed_collate(batch):
    t = time.process_time()
    out = default_collate(batch)
    out["bench_collate_s"] = torch.tensor(time.process_time() - t)
    return out


def collate_in_worker(ds, batches: int, batch: int) -> float:
    """CPU ms per item of torch's default collate in a DataLoader worker (shared-memory output)."""
    loader = DataLoader(Ready(ds), batch_size=batch, num_workers=1, collate_fn=_timed_collate)
    seconds = [float(b["bench_collate_s"]) for _, b in zip(range(batches + 1), loader)][1:]
    return sum(seconds) / (batches * batch) * 1e3


def measured(fn, *args) -> dict:
    """``fn(*args)`` (a number or a dict of numbers), rounded, with the 1-min load average before
    and after."""
    before = os.getloadavg()[0]
    value = fn(*args)
    value = value if isinstance(value, dict) else {"value": value}
    value = {k: round(v, 2) for k, v in value.items()}
    return {**value, "load_average": [round(before, 2), round(os.getloadavg()[0], 2)]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=34)
    ap.add_argument("--samples", type=int, default=240)
    ap.add_argument("--batch", type=int, default=12)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    from kitti_prep.adapters.monodepth2 import KittiPrepMonoDataset, read_split
    from kitti_prep.builder import build
    from kitti_prep.config import load_pipeline
    from kitti_prep.export import export
    from kitti_prep.synth import generate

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
            "cpus": os.cpu_count(),
            "tensors_per_sample": len(item),
            "mb_per_sample": round(sum(v.numel() * v.element_size() for v in item.values()) / 1e6, 2),
            "cpu_ms_per_sample": measured(cpu_per_sample, ds, 100),
            "collate_ms_per_sample_in_worker": measured(collate_in_worker, ds, 10, args.batch),
            "samples_per_s": {f"workers_{w}": measured(throughput, ds, w, args.samples, args.batch)
                              for w in (0, 2)},
            "ready_items_samples_per_s": {
                f"workers_{w}": measured(throughput, Ready(ds), w, args.samples, args.batch)
                for w in (0, 2)},
        }
    result["collate_bound_samples_per_s"] = round(
        2 * 1000 / result["collate_ms_per_sample_in_worker"]["value"], 1)
    result["target"] = {"samples_per_s_2_workers": 200,
                        "met": result["samples_per_s"]["workers_2"]["samples_per_s"] >= 200}
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
