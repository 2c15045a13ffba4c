"""``kitti-prep build``: read a KITTI split and write HDF5 shards plus a manifest."""

from __future__ import annotations

import argparse
import sys

from kitti_prep.commands import add_quiet


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("build", help="build HDF5 shards of a split",
                       description="Read a KITTI split (or the synthetic one), build resized "
                                   "t-1/t/t+1 triplets and write HDF5 shards with a manifest.")
    p.add_argument("--split", required=True,
                   help="flow2015, flow2015_multiview, raw, odometry, tracking, or a pipeline "
                        "file (a path ending in .toml)")
    p.add_argument("--root", help="the split's folder (default $KITTI_ROOT/<subdir>, see data/README.md)")
    p.add_argument("--out", default="shards", help="output folder (default: shards)")
    p.add_argument("--masks", help="COCO JSON of instance masks (file names relative to --root)")
    p.add_argument("--workers", type=int, default=1, help="parallel processes (one per task)")
    p.add_argument("--executor", choices=("local", "dask"), default="local",
                   help="run tasks in a local pool or on a Dask cluster")
    p.add_argument("--scheduler", help="Dask scheduler address tcp://HOST:PORT (with --executor dask)")
    p.add_argument("--egomotion", choices=("vo", "gt", "none"),
                   help="override the pipeline's ego-motion source")
    p.add_argument("--retries", type=int, default=0, help="tries again for a failed task")
    p.add_argument("--max-sequences", type=int, help="only the first N sequences (N >= 1)")
    p.add_argument("--hash-inputs", action="store_true",
                   help="tell changed input files by their content (sha256) instead of size and "
                        "modification time when deciding which shards a rerun can reuse")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an earlier build of another configuration in --out")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    add_quiet(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import json
    from dataclasses import asdict

    from kitti_prep.build.builder import build
    from kitti_prep.stages.pipeline_config import load_pipeline
    from kitti_prep.build.executors import make_executor

    config = load_pipeline(args.split)
    if args.egomotion:
        config = config.with_stage_params("egomotion", source=args.egomotion)
    def warn(line: str) -> None:  # -q silences progress bars only, never warnings
        print(f"kitti-prep: warning: {line}", file=sys.stderr)

    with make_executor(args.executor, args.workers, args.scheduler) as executor:
        report = build(config, args.root, args.out, masks=args.masks, workers=args.workers,
                       executor=executor, max_sequences=args.max_sequences,
                       progress=not args.quiet, warn=warn, overwrite=args.overwrite,
                       retries=args.retries, hash_inputs=args.hash_inputs)
    if args.json:
        print(json.dumps(asdict(report), sort_keys=True))
    else:
        reused = f", {report.tasks_reused} reused" if report.tasks_reused else ""
        print(f"wrote {report.n_triplets} triplets ({report.n_frames} frames) in "
              f"{report.n_shards} shard(s){reused} to {report.out} in {report.seconds:.1f} s "
              f"({report.frames_per_second:.1f} frames/s); skipped {report.skipped_frames} "
              f"frame(s) and {report.skipped_triplets} triplet(s) (see manifest.json)")
    return 0
