"""Can ObjMotion-net learn object motion when the depth is exact? Prints JSON.

Run on the data and depth stage of a learning benchmark (``tests/bench/bench_learning.py
--work DIR``; about 2 minutes per input on 2 cores)::

    .venv/bin/python tests/bench/bench_objmotion_oracle.py --work DIR \
        --checkpoint DIR/depth/checkpoint-4500.pt

``--config`` must be the one that made DIR (``smoke`` for a ``bench_learning.py --config
smoke`` folder): data of another configuration is not deleted and remade but refused, unless
``--overwrite`` says so.

The ``objmotion`` stage (Depth-net frozen, ``L_p + L_gc`` train ObjMotion-net) on the
benchmark's training triplets, with Depth-net's output replaced by the synthesiser's exact
depth of each frame (nearest pixel at the shards' size, disparity area-averaged for the coarse
scales; sky at 1000 m): what is left to learn is ObjMotion-net's alone, so a run that stays at
the ego-motion on the boxes says the net cannot learn it from its input, not that depth was
wrong. Each ``--obj-input`` trains in ``DIR/oracle_<input>`` (no flip, since the exact depth
is not mirrored; colour jitter as in training), and every checkpoint is scored with ``evaluate
boxes`` on the tracking split (the boxes move by the object motion alone, so Depth-net's own
depth there does not enter): mean bird's-view / 3D IoU over all matched objects and the moving
ones, beside ``ego_*``, the same boxes moved by the ego-motion alone.

``features`` describes what ObjMotion-net's layers make of its input on the first
``--feature-samples`` training triplets, untrained (seeded as the run starts) and after the
run (and ``torch_default_init``: the untrained net with torch's default initialisation
of its convolutions instead of its own): the pooled output of its convolutions per instance, ``mean_abs`` (their mean magnitude),
``spread`` (the standard deviation across instances over ``mean_abs``, averaged over channels:
near 0, every instance looks the same to the prediction layer) and ``zero`` (the share of
pooled features that are exactly 0, i.e. ReLUs dead for every pixel); ``mask_share_median``
is the median share of the image that an instance's mask at t covers.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from pathlib import Path

SKY_M = 1000.0


class ExactDepth:
    """A :class:`~kitti_prep.train.data.TripletDataset` whose samples also carry the exact
    depth ``exact_depth`` (3, H, W) float32 metres of frames t-1, t, t+1."""

    def __init__(self, base, gt_root: Path):
        self.base, self.gt_root = base, gt_root

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, item) -> dict:
        import cv2
        import numpy as np
        import torch

        from kitti_prep.synth.groundtruth import SequenceGT

        s = self.base[item]
        drive, frame = s["key"].split("/")
        gt = SequenceGT(self.gt_root / drive)
        h, w = s["instances"].shape[1:]
        frames = []
        for t in (int(frame) - 1, int(frame), int(frame) + 1):
            d = cv2.resize(gt.depth(t).astype(np.float32), (w, h),
                           interpolation=cv2.INTER_NEAREST)
            frames.append(np.where(np.isfinite(d) & (d > 0), np.minimum(d, SKY_M), SKY_M))
        s["exact_depth"] = torch.from_numpy(np.stack(frames))
        return s


def install_oracle() -> None:
    """Make the trainer's forward pass use each batch's ``exact_depth`` instead of Depth-net."""
    import torch
    import torch.nn.functional as F

    from kitti_prep.train import loop, objective
    from kitti_prep.train.depth_net import SCALES, disparity_to_depth
    from kitti_prep.train.depth_pass import DepthPass

    current = {}
    forward = objective.forward_losses

    def forward_with_exact_depth(batch, *args, **kwargs):
        current["depth"] = batch["exact_depth"]
        return forward(batch, *args, **kwargs)

    def exact_depth_pass(depth_net, images, K, baseline, width, frames, frozen,
                         scale_mode="pyramid"):
        b, _, _, h, w = images.shape
        depth = current["depth"].to(images.device)[:, frames]  # (B, F, H, W)
        depth = depth.transpose(0, 1).reshape(-1, 1, h, w)
        nf = len(frames)
        fx, base, wid = K[:, 0, 0].repeat(nf), baseline.repeat(nf), width.repeat(nf)
        if bool((base <= 0).any()):
            raise ValueError("the oracle's depth is not mirrored: train without flips")
        frac = (fx * base / wid).view(-1, 1, 1, 1) / depth  # disparity, fraction of the width
        disp, disp_px, depths = [], [], []
        for s in SCALES:
            d = frac if s == 0 else F.interpolate(frac, size=(h >> s, w >> s), mode="area")
            disp.append(d)
            disp_px.append(d * wid.view(-1, 1, 1, 1) / 2**s)
            depths.append(disparity_to_depth(d, fx, base, wid))
        with torch.no_grad():
            return DepthPass(list(frames), disp, disp_px, depths)

    loop.forward_losses = forward_with_exact_depth
    objective.run_depth_net = exact_depth_pass


def use_torch_default_init() -> None:
    """Make every new ObjMotion-net start with torch's default initialisation of its
    convolutions (``--torch-init``), in place of its own He-normal weights and zero biases."""
    from kitti_prep.train import objmotion_net

    own = objmotion_net.ObjMotionNet.__init__

    def init(self, *args, **kwargs):
        own(self, *args, **kwargs)
        for conv in self.convs:
            if hasattr(conv, "reset_parameters"):
                conv.reset_parameters()

    objmotion_net.ObjMotionNet.__init__ = init


def features(obj_net, data, samples: int) -> dict:
    """Statistics of ``obj_net``'s pooled convolution features over the instances of the
    first ``samples`` triplets of ``data`` (module docstring)."""
    import numpy as np
    import torch
    from torch.utils.data import default_collate

    from kitti_prep.train.data import to_float_images
    from kitti_prep.train.instance_input import objmotion_input, select_instances
    from kitti_prep.train.objmotion_net import EGO_CHANNELS, matrix_to_motion

    pooled, shares = [], []
    obj_net = obj_net.eval()
    for i in range(min(samples, len(data))):
        batch = default_collate([data.base[i]])
        left, _ = to_float_images(batch, "cpu")
        labels = batch["instances"].long()
        bi, ii = select_instances(labels[:, 1], batch["instance_class"], limit=64)
        if not len(bi):
            continue
        with torch.no_grad():
            x = objmotion_input(obj_net, left, labels, batch["K"], bi, ii)
            n, _, h, w = x.shape
            ego = matrix_to_motion(batch["T_src_tgt"][bi]).reshape(n, EGO_CHANNELS, 1, 1)
            y = obj_net.convs(torch.cat([x, ego.expand(n, EGO_CHANNELS, h, w)], 1))
        pooled.append(y.mean(dim=(2, 3)))
        shares += (labels[bi, 1] == ii.view(-1, 1, 1)).float().mean(dim=(1, 2)).tolist()
    f = torch.cat(pooled)  # (instances, channels)
    mean_abs = float(f.abs().mean())
    return {"instances": int(f.shape[0]), "mean_abs": round(mean_abs, 5),
            "spread": round(float(f.std(0).mean()) / mean_abs, 4) if mean_abs else None,
            "zero": round(float((f == 0).float().mean()), 4),
            "mask_share_median": round(float(np.median(shares)), 5)}


def boxes(ckpt: Path, paths: dict) -> dict:
    """``evaluate boxes`` of one checkpoint on the tracking split (:func:`box_summary`)."""
    from kitti_prep.evaluate.benchmark import evaluate_boxes
    from kitti_prep.train import predict
    from tests.bench.bench_learning import box_summary

    pred = ckpt.parent / f"preds-tracking-{ckpt.stem}.h5"
    predict(ckpt, paths["tracking_shards"], pred, quiet=True)
    rows = []
    for label_file in sorted((paths["tracking_root"] / "training" / "label_02").glob("*.txt")):
        rows += evaluate_boxes(pred, paths["tracking_root"], label_file.stem)["objects"]
    return box_summary(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", required=True, help="a bench_learning.py working folder")
    ap.add_argument("--checkpoint", required=True,
                    help="a depth-stage checkpoint of that folder (its Depth-net predicts "
                         "the tracking split's depth, which the boxes do not use)")
    ap.add_argument("--config", default="cpu",
                    help="the configuration that made --work's data (bench_learning.py's "
                         "--config; another one is refused: its data would be remade)")
    ap.add_argument("--overwrite", action="store_true",
                    help="remake --work's data when it was made from other inputs")
    ap.add_argument("--obj-input", nargs="+", choices=("crop", "full"), default=["crop", "full"])
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--save-every", type=int, default=100)
    ap.add_argument("--ema-decay", type=float, default=0.0,
                    help="train --ema-decay (default 0: the last step's weights)")
    ap.add_argument("--torch-init", action="store_true",
                    help="ObjMotion-net with torch's default initialisation of its "
                         "convolutions (runs in DIR/oracle_<input>_torch_init)")
    ap.add_argument("--feature-samples", type=int, default=40)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", str(args.threads))
    import torch

    torch.set_num_threads(args.threads)
    from kitti_prep.train import ModelConfig, TrainConfig, TripletDataset, train
    from kitti_prep.train.loop import load_networks
    from tests.bench.bench_learning import CONFIGS, make_data

    cfg = CONFIGS[args.config]
    work = Path(args.work)
    paths = make_data(work, cfg, keep=True, overwrite=args.overwrite)
    install_oracle()
    if args.torch_init:
        use_torch_default_init()
    data = ExactDepth(TripletDataset(paths["raw_shards"], flip="none", crop=cfg["crop"], seed=0),
                      paths["raw_root"] / "synth_gt" / "raw")
    out = {"checkpoint": str(args.checkpoint), "steps": args.steps, "ema_decay": args.ema_decay,
           "torch_init": args.torch_init, "runs": {}}
    for mode in args.obj_input:
        t = time.time()
        run = work / (f"oracle_{mode}" + ("_torch_init" if args.torch_init else ""))
        if run.exists():
            print(f"bench: replacing {run} (an earlier oracle run)", file=sys.stderr, flush=True)
            shutil.rmtree(run)
        model = ModelConfig(cfg["encoder"], cfg["base_width"], obj_input=mode)
        tc = TrainConfig(stage="objmotion", steps=args.steps, batch=cfg["batch"],
                         save_every=args.save_every, ema_decay=args.ema_decay, model=model)
        torch.manual_seed(tc.seed)  # the run's fresh ObjMotion-net
        fresh = model.build()[1]
        untrained = features(fresh, data, args.feature_samples)
        for conv in fresh.convs:
            if isinstance(conv, torch.nn.Conv2d):
                conv.reset_parameters()  # torch's default initialisation
        torch_default = features(fresh, data, args.feature_samples)
        train(data, run, tc, init=args.checkpoint, quiet=True)
        trained = time.time() - t
        steps = sorted(int(p.stem.split("-")[1]) for p in run.glob("checkpoint-*.pt"))
        rows = {f"step {s}": boxes(run / f"checkpoint-{s}.pt", paths) for s in steps}
        last = features(load_networks(run / f"checkpoint-{steps[-1]}.pt")[1], data,
                        args.feature_samples)
        out["runs"][mode] = {"seconds_train": round(trained, 1),
                             "seconds_total": round(time.time() - t, 1), "boxes": rows,
                             "features": {"untrained": untrained, f"step {steps[-1]}": last,
                                          "torch_default_init": torch_default}}
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    sys.exit(main())
