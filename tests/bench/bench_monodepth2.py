"""Benchmark the monodepth2 adapter through torch's DataLoader at 192x640; print JSON.

Run: ``.venv/bin/python tests/bench/bench_monodepth2.py [--frames 34] [--samples 600]
[--batch 12] [--rounds 2] [--monodepth2 CHECKOUT]``

Data: the synthetic generator writes a ``raw`` drive at 192x640 and ``kitti_prep.build``
turns it into shards with the raw pipeline's defaults; ``kitti-prep export --format monodepth2``
writes its split lines (both cameras). The dataset is
:class:`kitti_prep.adapters.monodepth2.KittiPrepMonoDataset` as monodepth2's trainer creates it
for training: frame_idxs ``[0, -1, 1, "s"]`` (three frames + stereo), 4 scales,
``is_train=True`` (colour jitter and flip each with probability 1/2), monodepth2's default batch
size of 12, torch's default collate (as monodepth2's ``DataLoader``).

With ``--monodepth2 CHECKOUT`` (a nianticlabs/monodepth2 folder: ``datasets/`` and
``kitti_utils.py``) its own ``KITTIRAWDataset`` reads the same frames from the synthetic drive's
PNGs with the same options, side by side (``img_ext=".png"``, lines ``<date>/<drive> <frame>
<side>``). Two shims make its 2019 code run on today's libraries, neither changing its work:
``PIL.Image.ANTIALIAS`` is ``LANCZOS`` (the same filter, renamed), and
``ColorJitter.get_params``, which now returns the drawn numbers, returns a function applying
that one draw as ``ColorJitter`` does (what it returned when monodepth2 was written). The
synthetic drive has velodyne scans, which make monodepth2's dataset build ``depth_gt`` for every
sample; the shards have none (the ``depth_gt`` stage is off by default), so its ``load_depth``
is turned off and both datasets make the same keys.

Figures (each with the load average, 1 min, before and after it: the cores are shared, so the
CPU times are the figures to compare; wall-clock rates only within one run):
- ``breakdown_ms_per_sample``: CPU time of ``dataset[i]`` in this process (no DataLoader), split
  into the shard read, the colour jitter, the float conversion and the rest (pyramid, flips, K,
  extras).
- ``moving_a_ready_sample_2_workers``: two workers returning one sample made beforehand, so
  that the CPU per item is the cost of moving it alone: as float32 through torch's collate (each
  key stacked into new shared memory, one page fault per 4 KiB in the worker and again in the
  main process) and ``shipped``, written with its batch, as float32, into a shared region the
  worker reuses, which the main process receives as views (:mod:`kitti_prep.train.transport`,
  what crosses now).
- ``loaders``: for each dataset and W = 0 and 2 workers, ``--rounds`` interleaved runs of
  ``DataLoader(random sampler, batch, num_workers=W)`` over one epoch of ``--samples`` items
  after four warm-up batches (tests/bench/loader_timing.py): wall-clock ``samples_per_s`` and
  the CPU time per item (user + system, and system alone) of the main process and of the
  workers; ``cpu_ms_per_item`` is their sum over the whole epoch (worker start-up included,
  which a short epoch pays) and ``steady_cpu_ms_per_item`` over the timed window (what each
  further item costs: what a training epoch of tens of thousands of items pays);
  ``two_idle_cores_samples_per_s`` is what that CPU time gives on two idle cores (``2000 /
  cpu_ms_per_item`` with workers), ``steady_two_idle_cores_samples_per_s`` the same for the
  steady state.
- ``ratios``: kitti-prep against monodepth2 per W: of wall-clock rates, of CPU per item and of
  steady CPU per item (medians over rounds).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import torch  # noqa: E402
from loader_timing import epoch  # noqa: E402
from torch.utils.data import Dataset, get_worker_info  # noqa: E402

SIZE = (192, 640)
FRAME_IDS = [0, -1, 1, "s"]


def throughput(ds, workers: int, samples: int, batch: int) -> dict:
    """One epoch through the DataLoader (tests/bench/loader_timing.py), with what its CPU per
    item gives on two idle cores, over the whole epoch and in the steady state."""
    r = epoch(ds, workers, samples, batch, count=lambda b: b[("color", 0, 0)].shape[0])
    cores = 2000 if workers else 1000
    r["two_idle_cores_samples_per_s"] = cores / r["cpu_ms_per_item"]
    r["steady_two_idle_cores_samples_per_s"] = cores / r["steady_cpu_ms_per_item"]
    return r


class Ready(Dataset):
    """One sample made once, returned as is (``float32``: what crossed from a worker before)
    or shipped with its batch through a shared region from a worker (``shipped``: what crosses
    now): the cost of moving a sample alone."""

    def __init__(self, sample: dict, how: str):
        self.sample, self.how = sample, how

    def __len__(self):
        return 10 ** 6

    def __getitem__(self, i):
        from kitti_prep.adapters.monodepth2 import to_float

        return to_float(self.sample)

    def __getitems__(self, indices):
        from kitti_prep.adapters.monodepth2 import _is_image, to_float
        from kitti_prep.train.transport import ship_batch

        if self.how == "float32" or get_worker_info() is None:
            return [to_float(self.sample) for _ in indices]
        return ship_batch(self, [self.sample] * len(indices), list(self.sample),
                          to_float=[k for k in self.sample if _is_image(k)])


def breakdown(ds, samples: int) -> dict:
    """CPU ms per ``ds[i]`` in this process and its parts (timers wrapped around each part)."""
    from kitti_prep.adapters import color_jitter, monodepth2

    spent = {"read": 0.0, "jitter": 0.0, "to_float": 0.0}

    def timed(part, fn):
        def run(*args):
            t = time.process_time()
            out = fn(*args)
            spent[part] += time.process_time() - t
            return out
        return run

    class Shards:
        def __init__(self, shards):
            self.shards = shards

        def __getitem__(self, row):
            return timed("read", self.shards.__getitem__)(row)

    saved = ds._shards, color_jitter.Jitter.__call__, monodepth2.to_float
    ds._shards = Shards(saved[0])
    color_jitter.Jitter.__call__ = timed("jitter", saved[1])
    monodepth2.to_float = timed("to_float", saved[2])
    try:
        total = cpu_per_sample(ds, samples, reset=lambda: spent.update(dict.fromkeys(spent, 0.0)))
    finally:
        ds._shards, color_jitter.Jitter.__call__, monodepth2.to_float = saved
    parts = {k: v / samples * 1e3 for k, v in spent.items()}
    return {"total": total, **parts, "rest": total - sum(parts.values())}


def cpu_per_sample(ds, samples: int, reset=lambda: None) -> float:
    for i in range(4):
        ds[i % len(ds)]
    reset()
    t = time.process_time()
    for i in range(samples):
        ds[i % len(ds)]
    return (time.process_time() - t) / samples * 1e3


def measured(fn, *args) -> dict:
    """``fn(*args)`` (a number or a dict of numbers), rounded, with the 1-min load average before
    and after."""
    before = os.getloadavg()[0]
    value = fn(*args)
    value = value if isinstance(value, dict) else {"value": value}
    value = {k: round(v, 2) for k, v in value.items()}
    return {**value, "load_average": [round(before, 2), round(os.getloadavg()[0], 2)]}


def monodepth2_dataset(checkout: Path, root: Path, lines: list[str]):
    """monodepth2's own ``KITTIRAWDataset`` over the synthetic drive's PNGs (module docstring)."""
    import sys

    import PIL.Image
    from torchvision import transforms

    if not hasattr(PIL.Image, "ANTIALIAS"):
        PIL.Image.ANTIALIAS = PIL.Image.LANCZOS
    transforms.ColorJitter.get_params = staticmethod(_jitter_of_one_draw(transforms))
    sys.path.insert(0, str(checkout))
    from datasets import KITTIRAWDataset

    dates = {p.parent.name for p in root.glob("*/*_sync")}
    mono_lines = [f"{next(iter(dates))}/{line}" for line in lines]
    ds = KITTIRAWDataset(str(root), mono_lines, SIZE[0], SIZE[1], FRAME_IDS, 4, is_train=True,
                         img_ext=".png")
    ds.load_depth = False  # the shards have no depth_gt (its stage is off): neither side loads depth
    return ds


def _jitter_of_one_draw(transforms):
    """``ColorJitter.get_params`` as monodepth2 expects it (torchvision < 0.8): one draw, as a
    function applying it the way ``ColorJitter.forward`` applies its own draw."""
    from torchvision.transforms import functional as F

    draw = transforms.ColorJitter.get_params
    ops = (F.adjust_brightness, F.adjust_contrast, F.adjust_saturation, F.adjust_hue)

    def get_params(brightness, contrast, saturation, hue):
        order, *factors = draw(brightness, contrast, saturation, hue)

        def apply(image):
            for i in order:
                image = ops[i](image, factors[i])
            return image
        return apply
    return get_params


def _median(values):
    values = sorted(values)
    return values[len(values) // 2] if len(values) % 2 else sum(values[len(values) // 2 - 1:][:2]) / 2


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=34)
    ap.add_argument("--samples", type=int, default=600)
    ap.add_argument("--batch", type=int, default=12)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--monodepth2", type=Path, help="a nianticlabs/monodepth2 checkout")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    from kitti_prep.adapters.monodepth2 import KittiPrepMonoDataset, read_split, to_float
    from kitti_prep.build.builder import build
    from kitti_prep.stages.pipeline_config import load_pipeline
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
        datasets = {"kitti_prep": ds}
        if args.monodepth2:
            datasets["monodepth2"] = monodepth2_dataset(args.monodepth2, tmp / "root", lines)
        sample = ds._sample(0)
        float_item = to_float(sample)
        result = {
            "lines": len(lines),
            "image_size": list(SIZE),
            "frame_idxs": [str(f) for f in FRAME_IDS],
            "num_scales": 4,
            "batch_size": args.batch,
            "cpus": os.cpu_count(),
            "tensors_per_sample": len(float_item),
            "mb_per_sample": {
                name: round(sum(v.numel() * v.element_size() for v in item.values()) / 1e6, 2)
                for name, item in (("uint8", sample), ("float32", float_item))},
            "breakdown_ms_per_sample": measured(breakdown, ds, 100),
            "moving_a_ready_sample_2_workers": {
                how: measured(throughput, Ready(sample, how), 2, args.samples, args.batch)
                for how in ("float32", "shipped")},
            "loaders": {name: {f"workers_{w}": [] for w in (0, 2)} for name in datasets},
        }
        for _ in range(args.rounds):
            for w in (0, 2):
                for name, d in datasets.items():
                    result["loaders"][name][f"workers_{w}"].append(
                        measured(throughput, d, w, args.samples, args.batch))
    loaders = result["loaders"]
    med = {name: {w: {k: _median([r[k] for r in runs])
                      for k in ("samples_per_s", "cpu_ms_per_item", "steady_cpu_ms_per_item")}
                  for w, runs in per_w.items()} for name, per_w in loaders.items()}
    result["medians"] = med
    if "monodepth2" in med:
        result["ratios"] = {w: {
            "samples_per_s": round(med["kitti_prep"][w]["samples_per_s"]
                                   / med["monodepth2"][w]["samples_per_s"], 1),
            "cpu_per_item": round(med["monodepth2"][w]["cpu_ms_per_item"]
                                  / med["kitti_prep"][w]["cpu_ms_per_item"], 1),
            "steady_cpu_per_item": round(med["monodepth2"][w]["steady_cpu_ms_per_item"]
                                         / med["kitti_prep"][w]["steady_cpu_ms_per_item"], 1)}
            for w in med["kitti_prep"]}
    rate = med["kitti_prep"]["workers_2"]["samples_per_s"]
    idle = 2000 / med["kitti_prep"]["workers_2"]["cpu_ms_per_item"]
    steady = 2000 / med["kitti_prep"]["workers_2"]["steady_cpu_ms_per_item"]
    ratio = result.get("ratios", {}).get("workers_2", {})
    result["target"] = {
        "samples_per_s_2_workers": 150, "ratio_vs_monodepth2_2_workers": 10,
        "samples_per_s": round(rate, 1), "two_idle_cores_samples_per_s": round(idle, 1),
        "steady_two_idle_cores_samples_per_s": round(steady, 1),
        "met_wall_clock": rate >= 150 and ratio.get("samples_per_s", 0) >= 10,
        "met_by_cpu_time": idle >= 150 and ratio.get("cpu_per_item", 0) >= 10,
        "met_by_steady_cpu_time": steady >= 150 and ratio.get("steady_cpu_per_item", 0) >= 10}
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
