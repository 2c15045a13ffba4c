"""``kitti-prep demo``: the whole job on built-in synthetic data, on a fresh machine.

Synthesises a small scene flow 2015 tree (with Mask R-CNN-like masks), builds the ``flow2015``
split from it (VO ego-motion, aligned instances, 192x640 triplets), prints the ``inspect``
table, verifies the shards and writes a preview PNG of the first triplet.
"""

from __future__ import annotations

import argparse

from kitti_prep.commands import add_quiet


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="synthesize a small KITTI tree, build, inspect, preview",
                       description="Synthesize a small scene flow 2015 tree with Mask R-CNN-like "
                                   "masks, build the flow2015 split from it, print the inspect "
                                   "table, verify the shards and write a preview PNG: the whole "
                                   "job on a fresh machine, no download.")
    p.add_argument("--out", default="kitti-prep-demo", help="work folder (default kitti-prep-demo)")
    p.add_argument("--scenes", type=int, default=4, help="synthetic scenes (default 4)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the synthetic world")
    p.add_argument("--workers", type=int, default=1, help="build processes")
    add_quiet(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import sys
    import time
    from pathlib import Path

    from kitti_prep.build.builder import build
    from kitti_prep.errors import ConfigError
    from kitti_prep.io.images import write_png
    from kitti_prep.commands.verify import ok_line
    from kitti_prep.shards import ShardDataset, verify
    from kitti_prep.shards.preview import render_preview
    from kitti_prep.shards.summary import format_summary, summarize
    from kitti_prep.synth import generate

    if args.scenes < 1:
        raise ConfigError(f"--scenes must be >= 1, got {args.scenes}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"demo --out {out} is a file; give a folder (it is created)")
    root, shards, preview = out / "scene_flow", out / "shards", out / "preview.png"
    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, file=sys.stderr))
    t0 = time.perf_counter()
    say(f"[1/4] synthesizing {args.scenes} scene flow 2015 scenes into {root}")
    generate("flow2015", root, seed=args.seed, sequences=args.scenes, frames=5, testing=0,
             progress=not args.quiet, overwrite=True)
    masks = root / "masks.json" if (root / "masks.json").is_file() else None
    say(f"[2/4] building the flow2015 split into {shards}")
    build("flow2015", root, shards, masks=masks, workers=args.workers, progress=not args.quiet,
          overwrite=True, warn=lambda line: print(f"kitti-prep: warning: {line}", file=sys.stderr))
    say("[3/4] inspecting and verifying the shards")
    print(format_summary(summarize(shards)))
    check = verify(shards)
    if not check.ok:
        for problem in check.problems:
            print(f"verify: {problem.line()}")
        raise ConfigError(f"the demo's shards in {shards} did not verify")
    print(f"verify: {ok_line(shards, check)}")
    say(f"[4/4] writing a preview of the first triplet to {preview}")
    with ShardDataset(shards) as ds:
        write_png(preview, render_preview(ds[0]))
    print(f"demo done in {time.perf_counter() - t0:.0f} s: synthetic tree {root}, shards {shards}, "
          f"preview {preview}")
    return 0
