"""``kitti-prep odometry``: stereo VO over one sequence, poses in the KITTI format, and the metric.

    kitti-prep odometry --split odometry --root DIR --sequence 06 --out 06.txt [--max-frames N] [-q]

Reads the sequence with the split's reader (odometry sequences, raw drives, scene flow multi-view
sequences), decodes each frame once, runs :class:`kitti_prep.odometry.vo.StereoVO` with a
progress bar, writes ``T_world_cam`` of the left camera per frame (first = identity) as 12-number
rows, and prints the KITTI odometry metric where ground-truth poses exist (the devkit rule for
paths over 100 m, else segments of 5..50 m starting at every frame).
"""

from __future__ import annotations

import argparse
import sys

from kitti_prep.commands import add_quiet

SPLITS = ("odometry", "raw", "flow2015_multiview")


def add_parser(sub) -> None:
    p = sub.add_parser("odometry", help="stereo visual odometry of a sequence (KITTI pose file + metric)",
                       description="Run the stereo VO over one sequence, write its poses in the KITTI "
                                   "12-number format and print the odometry metric when ground truth exists.")
    p.add_argument("--split", choices=SPLITS, default="odometry", help="layout of --root (default odometry)")
    p.add_argument("--root", help="the split's folder (default $KITTI_ROOT/<subdir>, see data/README.md)")
    p.add_argument("--sequence", required=True,
                   help="odometry sequence (06), raw drive (2011_09_26_drive_0001_sync) or multiview "
                        "sequence (testing_000012)")
    p.add_argument("--out", required=True, help="pose file to write (e.g. 06.txt)")
    p.add_argument("--max-frames", type=int, help="only the first N frames")
    p.add_argument("--json", action="store_true", help="print the metric as one JSON line")
    p.add_argument("--plot", metavar="PNG", help="also draw the trajectory (against GT) and VO quality")
    add_quiet(p)
    p.set_defaults(func=run)


def _sequence(split: str, root, name: str, max_frames):
    from kitti_prep.errors import DataLayoutError
    from kitti_prep.io import flow2015, odometry, raw

    if split == "odometry":
        images = "gray" if _has_gray(root, name) else "auto"  # grey cam 0/1, as libviso2 on KITTI
        specs = odometry.sequences(root, sequences=[name], images=images, max_frames=max_frames)
    elif split == "raw":
        specs = raw.sequences(root, sequences=[name], exclude_flow2015=False, max_frames=max_frames)
    else:
        specs = flow2015.multiview_sequences(root, sequences=[name], max_frames=max_frames)
    if not specs:
        raise DataLayoutError(f"sequence {name} not found under {root} (split {split})")
    return specs[0]


def _has_gray(root, name: str) -> bool:
    from pathlib import Path

    seq = Path(root) / "sequences" / str(name)
    return (seq / "image_0").is_dir() and (seq / "image_1").is_dir()


def run(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np
    from tqdm import tqdm

    from kitti_prep.build.planning import default_root
    from kitti_prep.commands.evaluate_odometry import format_metrics, metrics_json
    from kitti_prep.errors import ConfigError
    from kitti_prep.io.images import read_gray
    from kitti_prep.odometry.metric import evaluate_trajectory, short_rule_for, trajectory_distances
    from kitti_prep.odometry.stage import trajectory_from_pairs
    from kitti_prep.odometry.trajectory import write_trajectory
    from kitti_prep.odometry.vo import StereoVO

    if args.max_frames is not None and args.max_frames < 2:
        raise ConfigError(f"--max-frames must be at least 2, got {args.max_frames}")
    from pathlib import Path

    if Path(args.out).is_dir():
        raise ConfigError(f"--out {args.out} is a folder; give the pose file to write "
                          f"(e.g. {Path(args.out) / (args.sequence + '.txt')})")
    root = args.root if args.root else default_root(args.split)
    spec = _sequence(args.split, root, args.sequence, args.max_frames)
    cv2.setNumThreads(1)
    vo = StereoVO(spec.calib.K, spec.calib.baseline)
    indices, motions = [], []
    prev_index = None
    for f in tqdm(spec.frames, desc=f"vo {spec.sequence}", unit="frame", disable=args.quiet, file=sys.stderr):
        if prev_index is not None and f.index != prev_index + 1:
            vo.reset()  # a gap: trajectory_from_pairs bridges it at constant velocity
        motion = vo.step(read_gray(f.left_path), read_gray(f.right_path))
        indices.append(f.index)
        motions.append(motion)
        prev_index = f.index
    poses = trajectory_from_pairs(indices, motions)
    write_trajectory(args.out, poses)
    flagged = sum(1 for m in motions[1:] if m is not None and not m.ok)
    print(f"wrote {len(poses)} poses of {spec.sequence} to {args.out} "
          f"({flagged} of {max(len(poses) - 1, 0)} pairs flagged not ok)", file=sys.stderr)
    has_gt = all(f.pose is not None for f in spec.frames) and len(spec.frames) > 1
    if args.plot:
        from kitti_prep.plots.trajectory import write_trajectory_plot

        gt_world = np.stack([f.pose for f in spec.frames]) if has_gt else None
        write_trajectory_plot(args.plot, poses, gt_world, motions, title=f"sequence {spec.sequence}")
        print(f"wrote {args.plot}", file=sys.stderr)
    if has_gt:
        gt = np.stack([f.pose for f in spec.frames])
        ids = np.asarray(indices) - indices[0]
        if np.all(np.diff(ids) == 1):
            lengths, step = short_rule_for(float(trajectory_distances(gt)[-1]))
            m = evaluate_trajectory(gt, poses, lengths=lengths, step=step)
            print(metrics_json(m) if args.json else format_metrics(m))
    return 0
