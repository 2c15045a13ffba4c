"""``kitti-prep train``: train Depth-net / ObjMotion-net stage-wise from HDF5 shards."""

from __future__ import annotations

import argparse

from kitti_prep.commands import add_quiet

_DEFAULT_FLIP = {"depth": "swap", "joint": "mirror", "objmotion": "mirror"}
_ARCHITECTURE = ("encoder", "base_width", "obj_input", "disparity_maps")
"""The options that are fields of ``ModelConfig`` (a checkpoint's architecture)."""


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train", help="train Depth-net and ObjMotion-net from shards (needs torch)",
        description="Train the paper's networks one stage at a time: 'depth' (L_lrp + L_disp + "
                    "L_lr, monodepth's left-right consistency, + L_hint, the stereo matcher's "
                    "hints), 'joint' (L_p, L_lrp, L_disp, L_lr, L_gc, L_hint) or 'objmotion' "
                    "(L_p + L_gc, Depth-net frozen). "
                    "Writes RUN/checkpoint.pt (latest), RUN/checkpoint-STEP.pt (every "
                    "--save-every steps), RUN/curves.png (every loss term, redrawn at each "
                    "checkpoint; matplotlib, which the base install has through pykitti), RUN/log.csv (every loss term per step, flushed every "
                    "10 steps) and RUN/config.json. Multi-GPU / multi-node: start it with "
                    "torchrun (e.g. torchrun --nproc_per_node 2 -m kitti_prep train ...); "
                    "--batch is then the global batch, split over the processes.")
    p.add_argument("--shards", required=True, help="a build's output folder")
    p.add_argument("--stage", required=True, choices=("depth", "joint", "objmotion"))
    p.add_argument("--steps", type=int, required=True, help="total steps of the run")
    p.add_argument("--out", required=True, help="run folder")
    p.add_argument("--batch", type=int, default=2, help="batch size (default 2, the paper's)")
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    p.add_argument("--encoder", choices=("resnet18", "resnet50"),
                   help="Depth-net encoder; default resnet50, the paper's (GeoNet's) encoder "
                        "(with --init or --resume: the checkpoint's; another value is refused). "
                        "resnet18 is faster on CPU (tests/bench/bench_train.py times both) and is "
                        "what the CPU configuration of tests/bench/bench_learning.py uses")
    p.add_argument("--base-width", type=int,
                   help="encoder stem width (default 64, standard; smaller = tiny nets for smoke "
                        "tests; with --init or --resume: the checkpoint's)")
    p.add_argument("--obj-input", choices=("crop", "full"),
                   help="ObjMotion-net's image input: the instance's box resampled to 64x128 "
                        "with its viewing rays (default), or the paper's whole masked image")
    p.add_argument("--disparity-maps", type=int, choices=(1, 2),
                   help="Depth-net's maps per image: 2 (default, monodepth's: the left and the "
                        "right image's disparity, both views in the stereo loss and L_lr) or 1 "
                        "(the left map only)")
    p.add_argument("--encoder-weights", metavar="PTH",
                   help="torchvision-format ResNet weights (a local file) for the encoder")
    p.add_argument("--workers", type=int, default=0, help="DataLoader worker processes")
    p.add_argument("--resume", action="store_true", help="continue RUN from its checkpoint")
    p.add_argument("--init", metavar="CKPT", help="start from this checkpoint's weights")
    p.add_argument("--subset", choices=("train", "val", "all"), default="train",
                   help="which triplets of the manifest to train on (default train)")
    p.add_argument("--flip", choices=("none", "swap", "mirror"),
                   help="horizontal flip (default: swap for depth, mirror for joint/objmotion, "
                        "which keeps instance masks)")
    p.add_argument("--no-color-aug", action="store_true", help="no colour augmentation")
    p.add_argument("--crop", type=int, nargs=2, metavar=("H", "W"), help="random crop size")
    p.add_argument("--lambda-disp", type=float,
                   help="smoothness weight (default: the paper's 0.5 for the depth stage, "
                        "which pre-trains Depth-net, and 25 for joint)")
    p.add_argument("--lambda-gc", type=float,
                   help="geometric-constraint weight (default 1; 0 is the paper's ablation)")
    p.add_argument("--lambda-hint", type=float,
                   help="weight of L_hint, the pull towards OpenCV semi-global matching's "
                        "disparity where it explains the left image better than Depth-net "
                        "(default 1 in the depth and joint stages; 0: the paper's loss alone)")
    p.add_argument("--gc-centre", choices=("median", "mean"), default="median",
                   help="the instance centre that L_gc compares: the coordinate-wise median of "
                        "its 3D points (default: robust to mask pixels on the background) or "
                        "their mean (the paper's Eq. 5)")
    p.add_argument("--instance-stereo", choices=("pooled", "separate"), default="pooled",
                   help="how the stereo loss (L_lrp's left view) and L_hint average the "
                        "instance pixels: with the rest of the image (default, monodepth's) or "
                        "in a mean of their own beside the rest's, as L_p does")
    p.add_argument("--instance-depth", choices=("detached", "joint", "photometric"),
                   default="detached",
                   help="joint stage: whether L_p and L_gc train Depth-net on instance pixels "
                        "('joint', the paper's), L_p only ('photometric') or only "
                        "ObjMotion-net ('detached', default)")
    p.add_argument("--min-reprojection", action="store_true",
                   help="L_p with monodepth2's per-pixel minimum over the two source frames "
                        "and auto-masking of static pixels (default: the mean, the paper's)")
    p.add_argument("--lr-depth", type=float, default=1e-4)
    p.add_argument("--lr-objmotion", type=float, default=2e-4)
    p.add_argument("--lr-halve-at", type=int, nargs="+", metavar="STEP", default=(),
                   help="halve both learning rates once after each of these steps (e.g. 2700 "
                        "3600 for --steps 4500: monodepth's schedule, at 3/5 and 4/5 of the run; "
                        "default: constant rates)")
    p.add_argument("--ema-decay", type=float, default=0.0, metavar="D",
                   help="keep a moving average of the weights with this decay per step and "
                        "predict with it (0.999: about the last 1000 steps; default 0: none, "
                        "the paper's)")
    p.add_argument("--max-instances", type=int, default=16, help="instance slots per sample")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--save-every", type=int, default=500, help="steps between checkpoints")
    p.add_argument("--threads", type=int, help="torch CPU threads (default: torch's choice)")
    add_quiet(p)
    p.set_defaults(func=run)


def _curves_writer():
    """``RUN/curves.png`` after each checkpoint; without the [plot] extra, one note and none."""
    import sys

    from kitti_prep.plots import PlotDependencyError
    from kitti_prep.plots.curves import write_curves

    state = {"warned": False}

    def draw(run_dir) -> None:
        if state["warned"]:
            return
        try:
            write_curves(run_dir)
        except PlotDependencyError as exc:
            state["warned"] = True
            print(f"kitti-prep: note: no curves.png ({exc})", file=sys.stderr)

    return draw


def run(args: argparse.Namespace) -> int:
    from kitti_prep.commands import import_torch
    from kitti_prep.errors import ConfigError

    import_torch("train", getattr(args, "threads", None))
    from kitti_prep.train import ModelConfig, TrainConfig, TripletDataset, train
    subset = None if args.subset == "all" else args.subset
    data = TripletDataset(args.shards, subset=subset, flip=args.flip or _DEFAULT_FLIP[args.stage],
                          color_aug=not args.no_color_aug, crop=args.crop,
                          max_instances=args.max_instances, seed=args.seed)
    if len(data) == 0:
        raise ConfigError(f"no triplets in {args.shards} for subset {args.subset!r} (an evaluation "
                          "split puts every triplet in 'val'; pass --subset all or val)")
    chosen = {field: value for field in _ARCHITECTURE
              if (value := getattr(args, field)) is not None}  # the rest: ModelConfig's defaults
    cfg = TrainConfig(stage=args.stage, steps=args.steps, batch=args.batch,
                      lr_depth=args.lr_depth, lr_objmotion=args.lr_objmotion,
                      lr_halve_at=tuple(args.lr_halve_at),
                      lambda_disp=args.lambda_disp, lambda_gc=args.lambda_gc,
                      lambda_hint=args.lambda_hint,
                      gc_centre=args.gc_centre, instance_stereo=args.instance_stereo,
                      instance_depth=args.instance_depth,
                      min_reprojection=args.min_reprojection, ema_decay=args.ema_decay, seed=args.seed, workers=args.workers,
                      device=args.device, save_every=args.save_every,
                      encoder_weights=args.encoder_weights,
                      model=ModelConfig(**chosen))
    result = train(data, args.out, cfg, resume=args.resume, init=args.init, quiet=args.quiet,
                   on_checkpoint=_curves_writer(), chosen=tuple(chosen))
    losses = ", ".join(f"{k} {v:.4f}" for k, v in result.last.items())
    print(f"trained {args.stage} to step {result.step}: {losses or 'nothing to do'}; "
          f"checkpoint {result.checkpoint}, log {result.log}")
    return 0
