"""Benchmark training-data loading: HDF5 shards vs SfMLearner-style JPEG strips; print JSON.

Run: ``.venv/bin/python tests/bench/bench_loading.py [--frames 34] [--samples 600]``

Data: the synthetic generator writes a ``raw`` drive at 192x640 (so the build's resize is a
no-op and both formats hold identical pixels); ``kitti_prep.build`` turns it into shards
twice, with the raw pipeline's default (``compression = "none"``) and with gzip level 1. From the
same triplets the benchmark writes the format most peers use (SfMLearner's ``prepare_train_data``
output): per triplet one JPEG strip of the three left frames side by side (t-1, t, t+1), one of
the right frames, and a ``<frame>_cam.txt`` with the 9 numbers of K.

Readers, each returning the same tensors (left and right (3, H, W, 3) uint8, K):
- ``shards``: :class:`kitti_prep.train.TripletDataset` with the training defaults (swap flip
  with p = 0.5, colour-jitter parameters) and everything else a sample carries (ego-motion,
  VO quality, instance maps and classes);
- ``jpeg``: OpenCV decode of the two strips (BGR -> RGB), split into frames, K from the text;
- ``in_memory``: the shard samples held in memory (a copy per item): the DataLoader's own
  transfer ceiling, to tell reading costs from inter-process transfer costs.

Figures:
- ``samples_per_s``: wall-clock throughput through ``torch.utils.data.DataLoader`` (batch 4,
  one long random epoch as in training, so workers start once) with 0, 1 and 2 worker
  processes, after four warm-up batches (tests/bench/loader_timing.py). The machine has two
  cores shared with other users: the load average is reported next to it, and wall-clock
  figures are only comparable within one run.
- ``cpu_ms_per_sample``: CPU time of this process per sample with 0 workers
  (``time.process_time``, single thread), which does not depend on the load.
- ``cpu_ms_per_item_through_loader``: CPU time per sample of the main process and the workers
  together over each DataLoader run, worker start-up included (``getrusage`` of the process
  and its joined children): with workers it includes moving the samples (the shards' batches
  travel through reused shared regions, :mod:`kitti_prep.train.transport`; the other readers'
  through torch's collate); ``cpu_ratio_jpeg_vs_shards_through_loader`` compares the readers
  by it. ``steady_cpu_ms_per_item_through_loader`` and its ratio: the same after the warm-up
  batches (what each further item of a long epoch costs).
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
import numpy as np  # noqa: E402
import torch  # noqa: E402
from loader_timing import epoch  # noqa: E402
from torch.utils.data import Dataset  # noqa: E402

SIZE = (192, 640)


class JpegStripDataset(Dataset):
    """SfMLearner-style strips: ``left/<key>.jpg``, ``right/<key>.jpg``, ``left/<key>_cam.txt``."""

    def __init__(self, root: Path, keys: list[str]):
        self.root, self.keys = root, keys

    def __len__(self):
        return len(self.keys)

    def __getitem__(self, i):
        key = self.keys[i]
        out = {"key": key}
        for side in ("left", "right"):
            bgr = cv2.imread(str(self.root / side / f"{key}.jpg"))
            strip = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            h, w3 = strip.shape[:2]
            w = w3 // 3
            frames = np.stack([strip[:, j * w:(j + 1) * w] for j in range(3)])
            out[side] = torch.from_numpy(frames)
        cam = np.loadtxt(self.root / "left" / f"{key}_cam.txt", delimiter=",").reshape(3, 3)
        out["K"] = torch.from_numpy(cam.astype(np.float32))
        return out


class InMemoryDataset(Dataset):
    """The shard samples decoded once and kept as tensors: each item is a copy (``clone``), so
    a DataLoader moves exactly the same bytes. Its throughput is the transfer ceiling of the
    DataLoader itself (worker -> shared memory -> main process) on this machine."""

    def __init__(self, ds):
        self.items = [ds[i] for i in range(len(ds))]

    def __len__(self):
        return len(self.items)

    def __getitem__(self, i):
        return {k: (v.clone() if torch.is_tensor(v) else v) for k, v in self.items[i].items()}


def write_strips(shards: Path, root: Path) -> list[str]:
    from kitti_prep.shards import ShardDataset

    keys = []
    with ShardDataset(shards) as ds:
        for s in ds:
            key = s["key"].replace("/", "_")
            for side in ("left", "right"):
                (root / side).mkdir(parents=True, exist_ok=True)
                strip = np.concatenate(list(s[side]), axis=1)
                cv2.imwrite(str(root / side / f"{key}.jpg"), cv2.cvtColor(strip, cv2.COLOR_RGB2BGR))
            K = s["K"]
            (root / "left" / f"{key}_cam.txt").write_text(",".join(f"{v:.6f}" for v in K.ravel()))
            keys.append(key)
    return keys


def throughput(ds, workers: int, samples: int, batch: int = 4,
               count=lambda b: len(b["key"])) -> dict:
    """One long shuffled epoch (as in training: one sampler, workers started once) through
    the DataLoader, timed after four warm-up batches (tests/bench/loader_timing.py)."""
    return epoch(ds, workers, samples, batch, count)


def cpu_per_sample(ds, samples: int) -> float:
    """CPU milliseconds per ``ds[i]`` in this process, after 4 warm-up reads."""
    n = len(ds)
    for i in range(min(n, 4)):
        ds[i]
    t = time.process_time()
    for i in range(samples):
        ds[i % n]
    return (time.process_time() - t) / samples * 1e3


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=34)
    ap.add_argument("--samples", type=int, default=600)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    from kitti_prep.build.builder import build
    from kitti_prep.stages.pipeline_config import load_pipeline
    from kitti_prep.synth import generate
    from kitti_prep.train import TripletDataset

    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        generate("raw", tmp / "root", sequences=1, frames=args.frames, size=SIZE)
        config = load_pipeline("raw")
        gz = load_pipeline("raw")
        gz.shards = dict(gz.shards, compression="gzip", compression_opts=1)
        build(config, tmp / "root", tmp / "none", masks=tmp / "root" / "masks.json")
        build(gz, tmp / "root", tmp / "gzip", masks=tmp / "root" / "masks.json")
        keys = write_strips(tmp / "none", tmp / "jpeg")
        jpeg_bytes = sum(p.stat().st_size for p in (tmp / "jpeg").rglob("*.jpg"))
        readers = {
            "shards": TripletDataset(tmp / "none", flip="swap"),
            "shards_gzip": TripletDataset(tmp / "gzip", flip="swap"),
            "jpeg": JpegStripDataset(tmp / "jpeg", keys),
        }
        readers["in_memory"] = InMemoryDataset(readers["shards"])
        result = {
            "triplets": len(keys),
            "image_size": list(SIZE),
            "jpeg_mb_per_1000_triplets": jpeg_bytes / len(keys) * 1000 / 1e6,
            "cpu_ms_per_sample": {k: round(cpu_per_sample(ds, 200), 2)
                                  for k, ds in readers.items()},
            "samples_per_s": {},
        }
        result["cpu_ms_per_item_through_loader"] = {}
        result["steady_cpu_ms_per_item_through_loader"] = {}
        for name, ds in readers.items():
            runs = {f"workers_{w}": throughput(ds, w, args.samples) for w in (0, 1, 2)}
            for field, into in (("samples_per_s", "samples_per_s"),
                                ("cpu_ms_per_item", "cpu_ms_per_item_through_loader"),
                                ("steady_cpu_ms_per_item", "steady_cpu_ms_per_item_through_loader")):
                result[into][name] = {w: round(r[field], 2) for w, r in runs.items()}
        sps = result["samples_per_s"]
        cpu = result["cpu_ms_per_item_through_loader"]
        steady = result["steady_cpu_ms_per_item_through_loader"]
        result["ratio_shards_vs_jpeg"] = {
            w: round(sps["shards"][w] / sps["jpeg"][w], 2) for w in sps["shards"]}
        result["cpu_ratio_jpeg_vs_shards_through_loader"] = {
            w: round(cpu["jpeg"][w] / cpu["shards"][w], 2) for w in cpu["shards"]}
        result["steady_cpu_ratio_jpeg_vs_shards_through_loader"] = {
            w: round(steady["jpeg"][w] / steady["shards"][w], 2) for w in steady["shards"]}
        result["cpu_ratio_jpeg_vs_shards"] = round(
            result["cpu_ms_per_sample"]["jpeg"] / result["cpu_ms_per_sample"]["shards"], 2)
        result["target"] = {"samples_per_s_2_workers": 300, "ratio_vs_jpeg": 3.0,
                            "met": sps["shards"]["workers_2"] >= 300
                            and result["ratio_shards_vs_jpeg"]["workers_2"] >= 3.0,
                            "ratio_met_by_cpu_time":
                            result["cpu_ratio_jpeg_vs_shards_through_loader"]["workers_2"] >= 3.0,
                            "ratio_met_by_steady_cpu_time":
                            result["steady_cpu_ratio_jpeg_vs_shards_through_loader"]["workers_2"] >= 3.0}
    result["load_average_before_after"] = [round(load_before[0], 2), round(os.getloadavg()[0], 2)]
    result["cpus"] = os.cpu_count()
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
