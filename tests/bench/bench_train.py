"""Benchmark training steps per second per stage at batch 2 and 192x640; print JSON.

Run: ``.venv/bin/python tests/bench/bench_train.py [--encoders resnet18 resnet50] [--steps 3]
[--device cpu|cuda] [--threads 1]``

Data: a synthetic ``raw`` drive at 192x640 with its noisy Mask R-CNN-like masks, built into shards
by ``kitti_prep.build`` (VO ego-motion, aligned instances), read by
:class:`kitti_prep.train.TripletDataset` with the stage's default flip and colour jitter.

A step is what :func:`kitti_prep.train.train` does per step once the batch is loaded (loading is
measured by bench_loading.py): :func:`~kitti_prep.train.forward_losses`, backward, Adam, with the
paper's weights. After one warm-up step,
``--steps`` steps are timed: ``cpu_s_per_step`` is CPU time of this process
(``time.process_time``; with ``--threads 1`` a single thread, the load-independent figure on a
shared machine), ``wall_s_per_step`` the wall clock (on CUDA after synchronising), and
``steps_per_s = 1 / wall`` on CUDA, ``1 / cpu`` on CPU. The instances per step are reported
(ObjMotion-net runs once per instance).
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
from torch.utils.data import DataLoader  # noqa: E402

SIZE = (192, 640)
FLIP = {"depth": "swap", "joint": "mirror", "objmotion": "mirror"}


def bench_stage(shards: Path, stage: str, encoder: str, steps: int, device: str) -> dict:
    from kitti_prep.train import ModelConfig, TrainConfig, TripletDataset, forward_losses
    from kitti_prep.train.data import StepSampler
    from kitti_prep.train.loop import build_optimizer
    from kitti_prep.train.loss_weights import stage_weights

    torch.manual_seed(0)
    cfg = TrainConfig(stage=stage, steps=steps + 1, batch=2, device=device,
                      model=ModelConfig(encoder=encoder))
    depth_net, obj_net = cfg.model.build()
    depth_net.to(device).train(stage != "objmotion")
    obj_net.to(device).train(stage != "depth")
    for p in depth_net.parameters():
        p.requires_grad_(stage != "objmotion")
    opt = build_optimizer(cfg, depth_net, obj_net)
    weights = stage_weights(stage)
    ds = TripletDataset(shards, flip=FLIP[stage])
    loader = DataLoader(ds, batch_size=2, sampler=StepSampler(len(ds), 2, steps + 1))
    cpu, wall, inst = [], [], []
    for batch in loader:
        c, w = time.process_time(), time.perf_counter()
        terms, extra = forward_losses(batch, depth_net, obj_net, stage, weights, device)
        opt.zero_grad(set_to_none=True)
        terms["total"].backward()
        opt.step()
        if device == "cuda":
            torch.cuda.synchronize()
        cpu.append(time.process_time() - c)
        wall.append(time.perf_counter() - w)
        inst.append(len(extra.get("batch_index", ())))
    cpu, wall = cpu[1:], wall[1:]  # drop the warm-up step
    c, w = sum(cpu) / len(cpu), sum(wall) / len(wall)
    return {"cpu_s_per_step": round(c, 3), "wall_s_per_step": round(w, 3),
            "steps_per_s": round(1.0 / (w if device == "cuda" else c), 3),
            "instances_per_step": round(sum(inst[1:]) / len(cpu), 2)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--encoders", nargs="+", default=["resnet18", "resnet50"])
    ap.add_argument("--stages", nargs="+", default=["depth", "joint", "objmotion"])
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    torch.set_num_threads(args.threads)
    from kitti_prep.build.builder import build
    from kitti_prep.stages.pipeline_config import load_pipeline
    from kitti_prep.synth import generate

    load_before = os.getloadavg()
    result = {"batch": 2, "image_size": list(SIZE), "device": args.device,
              "device_name": torch.cuda.get_device_name() if args.device == "cuda" else "cpu",
              "torch_threads": args.threads, "stages": {}}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        generate("raw", tmp / "root", sequences=1, frames=args.frames, size=SIZE)
        build(load_pipeline("raw"), tmp / "root", tmp / "shards", masks=tmp / "root" / "masks.json")
        for enc in args.encoders:
            for stage in args.stages:
                result["stages"][f"{stage}/{enc}"] = bench_stage(tmp / "shards", stage, enc,
                                                                 args.steps, args.device)
    result["load_average_before_after"] = [round(load_before[0], 2), round(os.getloadavg()[0], 2)]
    result["cpus"] = os.cpu_count()
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
