"""``kitti-prep predict``: write preds.h5 (native-size disparity, per-instance motions)."""

from __future__ import annotations

import argparse

from kitti_prep.commands import add_quiet


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "predict", help="run a checkpoint over shards and write preds.h5 (needs torch)",
        description="Predict disparity and depth of frame t at native size and each instance's "
                    "pseudo and own motion (t->t-1, t->t+1) for every triplet; the file layout "
                    "is documented in kitti_prep.train.predict.")
    p.add_argument("--checkpoint", required=True, help="RUN/checkpoint.pt of kitti-prep train")
    p.add_argument("--shards", required=True, help="a build's output folder")
    p.add_argument("--out", required=True, help="the preds.h5 to write")
    p.add_argument("--subset", choices=("train", "val", "all"), default="all")
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    p.add_argument("--post-process", action="store_true",
                   help="blend each disparity with Depth-net's prediction for the mirrored image "
                        "(monodepth's post-processing: fixes the left border, where the right "
                        "image has no match; twice the work)")
    p.add_argument("--threads", type=int, help="torch CPU threads (default: torch's choice)")
    add_quiet(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from kitti_prep.commands import import_torch

    import_torch("predict", getattr(args, "threads", None))
    from kitti_prep.train import predict
    subset = None if args.subset == "all" else args.subset
    report = predict(args.checkpoint, args.shards, args.out, subset=subset, device=args.device,
                     post_process=args.post_process, quiet=args.quiet)
    print(f"wrote {report.n} predictions ({report.instances} instance motions) to {report.out}; "
          f"sizes from the {report.size_source} size")
    return 0
