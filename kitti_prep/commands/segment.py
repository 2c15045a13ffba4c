"""``kitti-prep segment``: run torchvision Mask R-CNN (local weights) over a split's left images."""

from __future__ import annotations

import argparse

from kitti_prep.commands import add_quiet


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("segment", help="Mask R-CNN instance masks of a split as COCO JSON",
                       description="Run torchvision's Mask R-CNN (ResNet-50-FPN, from a local "
                                   "weights file, never downloaded) over the left image of every "
                                   "frame of a split and write COCO JSON for 'build --masks'.")
    p.add_argument("--split", required=True,
                   help="flow2015, flow2015_multiview, raw, odometry, tracking, or a pipeline "
                        "file (a path ending in .toml)")
    p.add_argument("--root", help="the split's folder (default $KITTI_ROOT/<subdir>)")
    p.add_argument("--weights", required=True,
                   help="local maskrcnn_resnet50_fpn state_dict (.pth) for 91 COCO classes")
    p.add_argument("--device", default="cpu", help="cpu or cuda (default cpu)")
    p.add_argument("--batch", type=int, default=2, help="images per forward pass (default 2)")
    p.add_argument("--score-min", type=float, default=0.5,
                   help="drop detections below this score (default 0.5)")
    p.add_argument("--out", required=True, help="output COCO JSON")
    p.add_argument("--min-size", type=int, default=800,
                   help="torchvision's internal resize: shorter side in pixels (default 800)")
    p.add_argument("--max-size", type=int, default=1333,
                   help="torchvision's internal resize: longer side cap in pixels (default 1333)")
    p.add_argument("--detections-per-img", type=int, default=100,
                   help="most detections per image (default 100)")
    p.add_argument("--max-sequences", type=int, help="only the first N sequences")
    add_quiet(p)
    p.set_defaults(func=run)


def list_images(split: str, root: str | None, max_sequences: int | None = None
                ) -> list[tuple[str, str]]:
    """(file_name relative to the split root, path) of every left image the split's triplets
    can use (for splits with fixed triplet centres only the centres and their neighbours)."""
    from pathlib import Path

    from kitti_prep.build.planning import default_root, list_sequences
    from kitti_prep.stages.pipeline_config import load_pipeline

    config = load_pipeline(split)
    root_path = Path(root) if root is not None else default_root(config.reader)
    specs = list_sequences(config, root_path)
    if max_sequences is not None:
        specs = specs[:max_sequences]
    items, seen = [], set()
    for spec in specs:
        used = None
        if spec.triplet_centres is not None:  # e.g. scene flow 2015: only frames 09, 10, 11
            used = {c + d for c in spec.triplet_centres for d in (-1, 0, 1)}
        for frame in spec.frames:
            if used is not None and frame.index not in used:
                continue
            rel = frame.rel_path or str(Path(frame.left_path).relative_to(root_path).as_posix())
            if rel not in seen:
                seen.add(rel)
                items.append((rel, frame.left_path))
    return items


def run(args: argparse.Namespace) -> int:
    import sys
    from pathlib import Path

    from kitti_prep.errors import ConfigError, DataLayoutError
    from kitti_prep.instances.maskrcnn import segment_to_coco

    if args.batch < 1:
        raise ConfigError(f"--batch must be >= 1, got {args.batch}")
    if not 0.0 <= args.score_min <= 1.0:
        raise ConfigError(f"--score-min must be in [0, 1], got {args.score_min}")
    if args.device != "cpu" and not args.device.startswith("cuda"):
        raise ConfigError(f"--device must be cpu or cuda, got {args.device!r}")
    if not Path(args.weights).is_file():
        raise DataLayoutError(f"Mask R-CNN weights file {args.weights} does not exist (download "
                              "torchvision's maskrcnn_resnet50_fpn weights once and pass the file)")
    items = list_images(args.split, args.root, args.max_sequences)
    summary = segment_to_coco(items, args.weights, args.out, device=args.device, batch=args.batch,
                              score_min=args.score_min, progress=not args.quiet,
                              model_options={"min_size": args.min_size, "max_size": args.max_size,
                                             "detections_per_img": args.detections_per_img})
    print(f"wrote {summary['detections']} detections on {summary['images']} images to "
          f"{args.out}", file=sys.stdout)
    return 0
