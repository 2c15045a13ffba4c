"""Benchmark: peak memory of a build with a huge detections file vs a small one.

Run: ``.venv/bin/python tests/bench/bench_masks_rss.py [--frames 12] [--mb 200]``
Prints one JSON object.

A raw tree of ``--frames`` random 375 x 1242 stereo frames (one drive) is built twice with
``--masks``, each build in a fresh process (``kitti_prep.build``, one worker, ego-motion
``none``), and the process's peak resident set size (``ru_maxrss``) is reported:

* ``small``: 20 detections per image (cars, score 0.9);
* ``large``: the same 20 cars per image plus, to reach about ``--mb`` MB of COCO JSON,
  detections of random COCO classes with scores below 0.5, as a detector run with a low score
  threshold and many detections per image writes them (about 5,000 per image at 200 MB).
  Every RLE is of a real 375 x 1242 mask (30 random boxes: about 3.3 KB of JSON).

Both builds keep the same 20 instances per frame, so the difference is what the big file costs.

The figure of merit is ``rss_ratio`` = large / small peak RSS.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HW = (375, 1242)
REPO = Path(__file__).resolve().parents[2]

_CHILD = """
import json, resource, sys, time
from kitti_prep.build.builder import build
t0 = time.perf_counter()
report = build("raw", sys.argv[1], sys.argv[2], masks=sys.argv[3], overwrite=True)
print(json.dumps({"peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "seconds": time.perf_counter() - t0, "triplets": report.n_triplets}))
"""


def _tree(root: Path, frames: int) -> list[str]:
    sys.path.insert(0, str(REPO))  # run as a script: the tests package
    from tests.reliability.reliability_helpers import make_raw_tree

    make_raw_tree(root, frames=frames, hw=HW)
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("image_02/data/*.png"))


def _rles(n: int, seed: int) -> list[dict]:
    import numpy as np

    from kitti_prep.instances.segmentation import encode_mask

    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        m = np.zeros(HW, bool)
        for _ in range(30):
            y, x = rng.integers(0, HW[0] - 30), rng.integers(0, HW[1] - 40)
            m[y:y + 30, x:x + 40] = True
        out.append(encode_mask(m))
    return out


def _write(path: Path, files: list[str], per_image: int, cars: int, seed: int) -> int:
    """Write a COCO dataset JSON; returns the number of detections."""
    import numpy as np

    rng = np.random.default_rng(seed)
    rles = _rles(40, seed)
    images = [{"id": i + 1, "file_name": f, "height": HW[0], "width": HW[1]}
              for i, f in enumerate(files)]
    n = 0
    with open(path, "w") as fh:
        fh.write('{"images": ' + json.dumps(images) + ', "annotations": [')
        for img in images:
            for k in range(per_image):
                car = k < cars
                ann = {"id": n + 1, "image_id": img["id"],
                       "category_id": 3 if car else int(rng.integers(1, 91)),
                       "score": 0.9 if car else float(rng.random() * 0.5),
                       "segmentation": rles[int(rng.integers(len(rles)))]}
                fh.write(("," if n else "") + json.dumps(ann))
                n += 1
        fh.write('], "categories": [{"id": 3, "name": "car"}]}')
    return n


def _build(root: Path, out: Path, masks: Path) -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    proc = subprocess.run([sys.executable, "-c", _CHILD, str(root), str(out), str(masks)],
                          capture_output=True, text=True, env=env, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=12)
    parser.add_argument("--mb", type=float, default=200.0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        files = _tree(tmp / "raw", args.frames)
        per_rle = 3050  # bytes of one detection in the JSON, about
        per_image = max(20, int(args.mb * 1e6 / per_rle / len(files)))
        result = {"frames": args.frames, "image_hw": list(HW)}
        for name, n_per, cars in (("small", 20, 20), ("large", per_image, 20)):
            masks = tmp / f"{name}.json"
            t0 = time.perf_counter()
            n = _write(masks, files, n_per, cars, seed=1)
            write_s = time.perf_counter() - t0
            run = _build(tmp / "raw", tmp / f"out-{name}", masks)
            result[name] = {"json_mb": round(masks.stat().st_size / 1e6, 1), "detections": n,
                            "detections_per_image": n_per, "write_json_s": round(write_s, 1),
                            "peak_rss_mb": round(run["peak_rss_mb"], 1),
                            "build_s": round(run["seconds"], 2), "triplets": run["triplets"]}
        result["rss_ratio"] = round(result["large"]["peak_rss_mb"] / result["small"]["peak_rss_mb"], 3)
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
