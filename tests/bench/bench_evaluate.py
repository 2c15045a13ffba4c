"""CPU time of ``evaluate sceneflow`` per KITTI-size image (1242 x 375), one thread.

Writes N scenes of ground truth (a slanted plane, a moving box as foreground, 10 % of the GT
invalid) and a preds.h5 with depth, ego-motion and one object motion, then times the whole
evaluation (PNG decoding, view synthesis, interpolation, counts) and the maps on top.
Usage: ``.venv/bin/python tests/bench/bench_evaluate.py [N]``; prints one JSON object.
"""

import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # run as a script: the tests package
from tests.evaluate.evalfakes import BASELINE, FX, write_preds, write_scene  # noqa: E402

from kitti_prep.evaluate.benchmark import evaluate_outliers  # noqa: E402


def main(n: int = 10) -> dict:
    cv2.setNumThreads(1)
    h, w = 375, 1242
    rng = np.random.default_rng(0)
    v, u = np.mgrid[:h, :w]
    depth = 5.0 + 40.0 * (1 - v / h) + 0.01 * u
    disp = (FX * BASELINE / depth).astype(np.float32)
    obj = np.zeros((h, w), np.uint8)
    obj[200:300, 400:600] = 1
    T = np.eye(4, dtype=np.float32)
    T[2, 3] = -1.0
    To = T.copy()
    To[0, 3] = 0.3
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "sf"
        preds = []
        for i in range(n):
            valid = rng.random((h, w)) > 0.1
            flow = np.zeros((h, w, 2), np.float32)
            gt = {"disp_occ_0": disp, "disp_occ_0_valid": valid, "disp_occ_1": disp,
                  "disp_occ_1_valid": valid, "flow_occ": flow, "flow_occ_valid": valid,
                  "obj_map": obj}
            write_scene(root, f"{i:06d}", gt)
            preds.append({"key": f"{i:06d}/0000000010", "disp": disp, "depth": depth,
                          "instances": obj, "T_src_tgt": np.stack([np.eye(4), T]),
                          "pseudo_motion": np.stack([[np.eye(4), To]])})
        write_preds(Path(tmp) / "p.h5", preds)
        t0 = time.process_time()
        evaluate_outliers("sceneflow", root, pred_file=Path(tmp) / "p.h5")
        t1 = time.process_time()
        evaluate_outliers("sceneflow", root, pred_file=Path(tmp) / "p.h5", maps_dir=Path(tmp) / "m")
        t2 = time.process_time()
    return {"images": n, "size": [h, w], "cpu_s_per_image_sceneflow": round((t1 - t0) / n, 4),
            "cpu_s_per_image_with_maps": round((t2 - t1) / n, 4),
            "note": "process CPU time, one OpenCV/OMP thread"}


if __name__ == "__main__":
    print(json.dumps(main(int(sys.argv[1]) if len(sys.argv) > 1 else 10)))
