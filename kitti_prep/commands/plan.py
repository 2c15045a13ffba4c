"""``kitti-prep plan --drive-lengths FILE``: the sample counts a build would make, no image read."""

from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plan", help="count the triplets a build of a split would make, from frame numbers only",
        description="Count the triplets, frames lost at sequence ends and gaps, the split's "
                    "exclusions and the train/val assignment that a build would make, from a "
                    "list of sequences and their frames (no image is read).")
    p.add_argument("--drive-lengths", required=True, metavar="FILE",
                   help="'<drive> <frames>' lines, or one frame per line as public split files "
                        "name them ('<date>/<drive> <frame> l|r', '<date> <drive> <frame>', "
                        "'<drive> <10-digit frame>')")
    p.add_argument("--split", default="raw",
                   help="the pipeline whose exclusions and [assign] apply (default raw)")
    p.add_argument("--json", action="store_true", help="print the counts as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import json

    from kitti_prep.stages.pipeline_config import load_pipeline
    from kitti_prep.build.counts import plan_from_file
    from kitti_prep.shards.manifest import format_counts

    counts = plan_from_file(load_pipeline(args.split), args.drive_lengths)
    print(json.dumps(counts, sort_keys=True) if args.json else
          f"plan: split {counts['split']}\n" + format_counts(counts))
    return 0
