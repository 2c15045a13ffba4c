"""Build throughput against the decode floor, and peak memory against drive length.

Writes a raw-layout drive of N KITTI-size frames (the real scene flow 000046 stereo pair from
the real test samples (tests/sample_data.py), hard-linked, so every frame costs a real PNG decode), then measures:

- ``decode_floor_fps``: frames/s of decoding the same left+right PNGs alone (read_rgb);
- ``build_fps``: frames/s of ``kitti-prep build`` (decode + resize + triplets + write, no VO);
- ``ratio`` = build_fps / decode_floor_fps (target >= 0.7), with the decode stage's default two
  prefetch threads, and ``ratio_single_thread`` with ``prefetch = 0`` (everything on one thread);
- ``peak_rss_mb`` of a build in a fresh process at several drive lengths (must stay flat).

Run: ``.venv/bin/python tests/bench/bench_build.py [--frames 200] [--memory 100,400]``; prints JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from kitti_prep.io.poses import write_timestamps

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))  # run as a script: the tests package
from tests.sample_data import sample_data_dir  # noqa: E402

SHARED = sample_data_dir()
DATE = "2011_09_26"


def make_drive(root: Path, frames: int) -> Path:
    """A raw tree with one drive of ``frames`` frames (hard links to one real stereo pair)."""
    src = SHARED / "kitti_scene_flow_2015" / "training"
    date = root / DATE
    drive = date / f"{DATE}_drive_0001_sync"
    for cam, folder in (("image_02", "image_2"), ("image_03", "image_3")):
        data = drive / cam / "data"
        data.mkdir(parents=True)
        for i in range(frames):
            os.link(src / folder / "000046_10.png", data / f"{i:010d}.png")
        write_timestamps(drive / cam / "timestamps.txt",
                         1_317_041_000_000_000_000 + np.arange(frames, dtype=np.int64) * 103_000_000)
    shutil.copy(SHARED / "kitti_raw" / DATE / "calib_cam_to_cam.txt", date)
    return root


def decode_floor(root: Path, frames: int) -> float:
    import cv2

    from kitti_prep.io.images import read_rgb

    cv2.setNumThreads(1)
    drive = root / DATE / f"{DATE}_drive_0001_sync"
    start = time.perf_counter()
    for i in range(frames):
        read_rgb(drive / "image_02" / "data" / f"{i:010d}.png")
        read_rgb(drive / "image_03" / "data" / f"{i:010d}.png")
    return frames / (time.perf_counter() - start)


def run_build(root: Path, out: Path, workers: int = 1, prefetch: int = 2) -> dict:
    from kitti_prep.build.builder import build
    from kitti_prep.stages.pipeline_config import load_pipeline

    cfg = load_pipeline("raw").with_stage_params("egomotion", source="none")
    cfg = cfg.with_stage_params("decode", prefetch=prefetch)
    cfg.reader_options["exclude_flow2015"] = False
    cpu0 = time.process_time()
    report = build(cfg, root, out, workers=workers)
    return {"fps": report.frames_per_second, "seconds": report.seconds,
            "cpu_s": time.process_time() - cpu0, "timings": report.timings,
            "frames": report.n_frames, "disk_mb": sum(p.stat().st_size for p in out.glob("*.h5")) / 1e6,
            "peak_rss_mb": _vm_hwm_mb()}


def _vm_hwm_mb() -> float:
    """This process's own peak RSS (VmHWM); ru_maxrss would carry the parent's over fork+exec."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--memory", default="100,400", help="drive lengths for the memory check")
    parser.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:  # one build in a fresh process, for its peak RSS
        print(json.dumps(run_build(Path(args.child[0]), Path(args.child[1]))))
        return
    tmp = Path(tempfile.mkdtemp(prefix="kp-bench-build-"))
    try:
        root = make_drive(tmp / "raw", args.frames)
        decode_floor(root, 5)  # warm the page cache
        floor = decode_floor(root, args.frames)
        build = run_build(root, tmp / "out")
        serial = run_build(root, tmp / "out-serial", prefetch=0)
        memory = {}
        for n in [int(x) for x in args.memory.split(",") if x]:
            mroot = make_drive(tmp / f"raw{n}", n)
            out = subprocess.run([sys.executable, __file__, "--child", str(mroot), str(tmp / f"out{n}")],
                                 capture_output=True, text=True, check=True).stdout
            memory[n] = round(json.loads(out.strip().splitlines()[-1])["peak_rss_mb"], 1)
        print(json.dumps({
            "frames": args.frames, "image_size": [375, 1242], "stored_size": [192, 640],
            "decode_floor_fps": round(floor, 2), "build_fps": round(build["fps"], 2),
            "ratio": round(build["fps"] / floor, 3), "build_seconds": round(build["seconds"], 2),
            "build_fps_single_thread": round(serial["fps"], 2),
            "ratio_single_thread": round(serial["fps"] / floor, 3),
            "stage_seconds": {k: round(v, 3) for k, v in build["timings"].items()},
            "disk_mb": round(build["disk_mb"], 1), "peak_rss_mb_by_frames": memory,
            "cpu_count": os.cpu_count(), "loadavg": [round(x, 2) for x in os.getloadavg()],
        }, indent=1))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
