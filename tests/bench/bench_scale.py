"""Scale and reliability figures: throughput per executor, peak memory, random SIGKILLs.

Uses a raw-layout drive of KITTI-size frames (the real scene flow 000046 stereo pair from
the real test samples (tests/sample_data.py), hard-linked, as bench_build.py does), ego-motion off, and measures:

- ``decode_floor_fps``: frames/s of decoding the left+right PNGs alone, one process;
- ``throughput``: build frames/s (wall) with 1 and 2 local workers and a 2-worker Dask local
  cluster, each in a fresh process (plus their CPU seconds where the OS reports them);
- ``memory_peak_rss.build``: peak RSS (VmHWM) of an in-process build at several drive lengths;
- ``memory_peak_rss.reader``: RSS of a ShardDataset iterating every sample of those folders
  (after opening, every tenth of the way, at the end, peak);
- ``kills``: a build SIGKILLed at random points (after the lock, or mid-shard), in chains of
  several kills on one folder, then run to the end: shards and manifest compared byte for byte
  with an uninterrupted build, temporaries and orphan workers counted;
- the load average before and after each part (the machine is shared).

Run: ``.venv/bin/python tests/bench/bench_scale.py [--frames 200] [--memory 500,1000,5000]
[--kills 30] [--kill-frames 60] [--parts throughput,memory,kills]``; prints one JSON object.
Wall-clock figures are inflated by other load.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))  # run as a script: the tests package and kitti_prep from here

from bench_build import SHARED, decode_floor  # noqa: E402

ENV = {**os.environ, "OMP_NUM_THREADS": "1", "SOURCE_DATE_EPOCH": "1700000000",
       "PYTHONPATH": str(REPO)}


def make_drive(root: Path, frames: int) -> Path:
    """A raw tree with one drive of ``frames`` frames, hard links to one real stereo pair
    (like bench_build.make_drive, whose clock text runs past second 59 beyond 160 frames)."""
    import numpy as np

    from kitti_prep.io.poses import write_timestamps

    src = SHARED / "kitti_scene_flow_2015" / "training"
    date = root / "2011_09_26"
    drive = date / "2011_09_26_drive_0001_sync"
    stamps = 1317042164_000000000 + np.arange(frames, dtype=np.int64) * 103_000_000
    for cam, folder in (("image_02", "image_2"), ("image_03", "image_3")):
        data = drive / cam / "data"
        data.mkdir(parents=True)
        for i in range(frames):
            os.link(src / folder / "000046_10.png", data / f"{i:010d}.png")
        write_timestamps(drive / cam / "timestamps.txt", stamps)
    shutil.copy(SHARED / "kitti_raw" / "2011_09_26" / "calib_cam_to_cam.txt", date)
    return root


def load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def pipeline_toml(path: Path, frames_per_shard: int) -> Path:
    """The raw pipeline with ego-motion off and ``frames_per_shard`` frames per task."""
    from kitti_prep.stages.pipeline_config import load_pipeline

    cfg = load_pipeline("raw").to_dict()
    lines = [f"name = {json.dumps(cfg['name'])}", f"reader = {json.dumps(cfg['reader'])}", "",
             "[reader_options]", "exclude_flow2015 = false", ""]
    for stage in cfg["stages"]:
        if stage["name"] == "egomotion":
            stage = {"name": "egomotion", "source": "none"}
        lines += ["[[stages]]"] + [f"{k} = {json.dumps(v)}" for k, v in stage.items()] + [""]
    shards = {**cfg["shards"], "frames_per_shard": frames_per_shard}
    lines += ["[shards]"] + [f"{k} = {json.dumps(v)}" for k, v in shards.items() if v is not None]
    lines += ["", "[assign]"] + [f"{k} = {json.dumps(v)}" for k, v in cfg["assign"].items()]
    path.write_text("\n".join(lines) + "\n")
    return path


# ----------------------------------------------------------------------------- children
def child_build(root: str, out: str, toml: str, workers: int, executor: str) -> dict:
    """One build in this (fresh) process."""
    import cv2

    from kitti_prep.build.builder import build
    from kitti_prep.build.executors import make_executor

    cv2.setNumThreads(1)
    cpu0 = time.process_time()
    with make_executor(executor, workers) as ex:
        t0 = time.perf_counter()
        report = build(toml, root, out, workers=workers, executor=ex)
        wall = time.perf_counter() - t0
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = time.process_time() - cpu0 + children.ru_utime + children.ru_stime
    return {"fps": round(report.n_frames / wall, 2), "wall_s": round(wall, 2),
            "fps_per_cpu_second": round(report.n_frames / cpu, 2),
            "frames": report.n_frames, "shards": report.n_shards,
            "cpu_s_self": round(time.process_time() - cpu0, 2),
            "cpu_s_children": round(children.ru_utime + children.ru_stime, 2),
            "peak_rss_mb": round(_status_mb("VmHWM"), 1)}


def _status_mb(field: str) -> float:
    """``VmRSS`` (now) or ``VmHWM`` (peak) of this process from /proc/self/status, MB.

    Not ``getrusage().ru_maxrss``: Linux keeps that across fork and exec, so a child started
    by a big parent reports the parent's peak."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) / 1024
    raise RuntimeError(f"no {field} in /proc/self/status")


def _rss_mb() -> float:
    return _status_mb("VmRSS")


def child_read(out: str) -> dict:
    """Iterate every sample of a shard folder; RSS after opening, at the end, and the peak."""
    from kitti_prep.shards import ShardDataset

    t0 = time.perf_counter()
    n = 0
    with ShardDataset(out) as ds:
        base = _rss_mb()
        trace = {}
        step = max(1, len(ds) // 10)
        for i in range(len(ds)):
            sample = ds[i]
            n += int(sample["left"].shape[0] == 3)
            if i % step == 0:
                trace[i] = round(_rss_mb(), 1)
        end = _rss_mb()
    return {"samples": n, "seconds": round(time.perf_counter() - t0, 2),
            "rss_after_open_mb": round(base, 1), "rss_at_end_mb": round(end, 1),
            "rss_by_sample_mb": trace, "peak_rss_mb": round(_status_mb("VmHWM"), 1)}


def run_child(*args: str) -> dict:
    proc = subprocess.run([sys.executable, __file__, "--child", *args], capture_output=True,
                          text=True, env=ENV, cwd=REPO)
    if proc.returncode != 0:
        raise RuntimeError(f"child {args} failed: {proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


# ----------------------------------------------------------------------------- parts
def throughput(tmp: Path, frames: int) -> dict:
    root = make_drive(tmp / "tp_raw", frames)
    decode_floor(root, 5)
    cpu0 = time.process_time()
    floor = decode_floor(root, frames)
    floor_cpu = frames / (time.process_time() - cpu0)
    toml = pipeline_toml(tmp / "tp.toml", max(10, frames // 8))
    out = {"frames": frames, "frames_per_shard": max(10, frames // 8),
           "decode_floor_fps": round(floor, 2), "decode_floor_fps_cpu": round(floor_cpu, 2)}
    for name, workers, executor in (("local_1", 1, "local"), ("local_2", 2, "local"),
                                    ("dask_2", 2, "dask")):
        before = load()
        result = run_child("build", str(root), str(tmp / f"tp_{name}"), str(toml), str(workers),
                           executor)
        result.update(ratio_to_floor=round(result["fps"] / floor, 3), loadavg_before=before,
                      loadavg_after=load())
        out[name] = result
    same = all((tmp / "tp_local_1" / p.name).read_bytes() == p.read_bytes()
               for name in ("tp_local_2", "tp_dask_2")
               for p in sorted((tmp / name).glob("shard-*.h5")) + [tmp / name / "manifest.json"])
    out["identical_across_executors"] = same
    return out


def memory(tmp: Path, sizes: list[int]) -> dict:
    toml = pipeline_toml(tmp / "mem.toml", 500)
    build_rss, read_rss = {}, {}
    for n in sizes:
        root = make_drive(tmp / f"mem_raw{n}", n)
        out = tmp / f"mem_out{n}"
        before = load()
        result = run_child("build", str(root), str(out), str(toml), "1", "local")
        result.update(loadavg_before=before, loadavg_after=load(),
                      disk_mb=round(sum(p.stat().st_size for p in out.glob("*.h5")) / 1e6, 1))
        build_rss[n] = result
        read_rss[n] = run_child("read", str(out))
        shutil.rmtree(root, ignore_errors=True)
        shutil.rmtree(out, ignore_errors=True)
    return {"build": build_rss, "reader": read_rss}


def kills(tmp: Path, n_kills: int, frames: int = 60, chain: int = 5, seed: int = 0) -> dict:
    from tests.reliability.killing import kill_build, random_point

    root = make_drive(tmp / "kill_raw", frames)
    toml = pipeline_toml(tmp / "kill.toml", 10)

    def command(out: Path, workers: int) -> list[str]:
        return [sys.executable, "-m", "kitti_prep.cli", "build", "--split", str(toml), "--root",
                str(root), "--out", str(out), "-q", "--workers", str(workers)]

    ref = tmp / "kill_ref"
    subprocess.run(command(ref, 1), check=True, env=ENV, cwd=REPO, capture_output=True)
    names = sorted(p.name for p in ref.glob("shard-*.h5")) + ["manifest.json"]
    expected = {n: (ref / n).read_bytes() for n in names}
    rng = random.Random(seed)
    landed = finished_first = orphans = 0
    chains = []
    done = 0
    c = 0
    while done < n_kills:
        workers = 1 + c % 2
        out = tmp / f"kill_{c}"
        points = []
        for _ in range(min(chain, n_kills - done)):
            point = random_point(rng, len(names) - 1)
            result = kill_build(command(out, workers), out, point, ENV, REPO)
            points.append({"point": list(point), **{k: result[k] for k in ("killed", "at")}})
            landed += result["killed"]
            finished_first += not result["killed"]
            orphans += len(result["orphans"])
            done += 1
        final = subprocess.run(command(out, workers), env=ENV, cwd=REPO, capture_output=True,
                               text=True)
        got = {n: (out / n).read_bytes() if (out / n).is_file() else None for n in names}
        extra = sorted(p.name for p in out.glob("shard-*.h5") if p.name not in names)
        leftovers = sorted(p.name for p in out.iterdir()
                           if p.name.endswith(".tmp") or p.name == ".lock")
        chains.append({"workers": workers, "kills": points, "rerun_rc": final.returncode,
                       "identical": got == expected and not extra, "leftovers": leftovers})
        shutil.rmtree(out, ignore_errors=True)
        c += 1
    return {"frames": frames, "shards": len(names) - 1, "kills_tried": n_kills,
            "kills_landed": landed, "finished_before_kill": finished_first,
            "orphan_workers": orphans, "chains": len(chains),
            "chains_identical": sum(ch["identical"] for ch in chains),
            "chains_with_leftovers": sum(bool(ch["leftovers"]) for ch in chains),
            "detail": chains}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=200, help="drive length for throughput")
    parser.add_argument("--memory", default="500,1000,5000", help="drive lengths for memory")
    parser.add_argument("--kills", type=int, default=30, help="random SIGKILLs (0: none)")
    parser.add_argument("--kill-frames", type=int, default=60, help="drive length for the kills")
    parser.add_argument("--parts", default="throughput,memory,kills")
    parser.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        kind, *rest = args.child
        if kind == "build":
            root, out, toml, workers, executor = rest
            print(json.dumps(child_build(root, out, toml, int(workers), executor)))
        else:
            print(json.dumps(child_read(rest[0])))
        return
    tmp = Path(tempfile.mkdtemp(prefix="kp-bench-scale-"))
    parts = set(args.parts.split(","))
    result: dict = {"cpu_count": os.cpu_count(), "loadavg_start": load(),
                    "image_size": [375, 1242], "stored_size": [192, 640]}
    try:
        if "throughput" in parts:
            result["throughput"] = throughput(tmp, args.frames)
        if "kills" in parts and args.kills:
            result["kills"] = kills(tmp, args.kills, frames=args.kill_frames)
        if "memory" in parts:
            result["memory_peak_rss"] = memory(tmp, [int(x) for x in args.memory.split(",") if x])
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    result["loadavg_end"] = load()
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
