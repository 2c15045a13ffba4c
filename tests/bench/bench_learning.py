"""Learning benchmark: does the bundled trainer learn depth and object motion? Prints JSON.

Run (CPU configuration: ResNet-18 at base width 32 on whole 96x320 images, 128 training
drives of 12 frames; about 30 minutes on a quiet 2-core machine)::

    .venv/bin/python tests/bench/bench_learning.py --config cpu --work /tmp/bench_learning

Full configuration for a GPU (resnet50 at 192x640, the paper's schedule scaled down)::

    .venv/bin/python tests/bench/bench_learning.py --config gpu --device cuda --work DIR

The chain, all on synthetic KITTI with exact ground truth (:mod:`kitti_prep.synth`):

1. data: ``synth --split raw`` (training drives) built with its noisy Mask R-CNN-like masks and
   VO ego-motion; ``synth --split flow2015`` (another seed) built as the evaluation split;
   ``synth --split tracking`` (a third seed) built for the box evaluation;
2. ``train --stage depth`` with the paper's loss weights and the configuration's schedule (the
   CPU one: Adam 3e-4, halved at 3/5 and 4/5 of the steps; the GPU one: the paper's 1e-4,
   halved the same way) and a moving average of the weights (``train --ema-decay 0.999``, what
   the checkpoints are evaluated with), checkpoints at 1/4, 1/2, 3/4 and the end (plus the
   untrained net);
3. ``train --stage joint`` from the depth stage's last checkpoint, with ``L_gc`` and without it
   (``lambda_gc = 0``, the paper's ablation), the same average;
4. for each checkpoint: ``predict`` on the evaluation and tracking shards, then ``evaluate
   sceneflow`` (D1, D2, Fl, SF; bg / fg / all, pixel-weighted over the GT of the 16 training
   scenes), ``evaluate depth`` and ``evaluate boxes`` (bird's-view and 3D IoU of the labelled
   boxes moved by the predicted motion, overall and on the moving objects only), and abs rel
   against the synthesiser's dense depth split by objects / the rest and by range
   (``depth_by_range``: ``abs_rel_part`` is each part's share of the dense abs rel);
   ``post_processed``: D1 and the depth metrics again with ``predict --post-process``;
5. the row ``ego-motion only`` takes the joint stage's depth and replaces every instance motion
   by the ego-motion (what a method without ObjMotion-net would predict);
6. the paper's third stage: ``train --stage objmotion`` (Depth-net frozen) from the joint
   stage's last checkpoint on the ``flow2015_multiview`` build of synthetic scene flow testing
   scenes (:func:`make_multiview`: worlds of their own seed, frames 08-12, as the paper
   fine-tunes on KITTI's multi-view testing scenes), its checkpoints scored as the others
   (``objmotion@STEP``); ``--objmotion-steps 0`` leaves it out.

Every row also has ``near_objects`` (D1 and abs rel on object pixels nearer than 10 m, against
the exact depth), ``eigen_style`` (:func:`eigen_style`) and, in ``boxes``, the parked objects apart (``parked_bev_iou`` beside
``parked_ego_bev_iou``, the ego-motion's). ``--data-seed K`` draws every split from seeds
``4K .. 4K+3`` (0: the README's figures), so a second data seed is one command in a ``--work``
of its own. ``--instance-stereo``, ``--instance-depth`` and ``--min-reprojection`` set the
trainer's loss switches of the same names in every stage.

``--obj-input full`` trains the joint stages with the paper's whole-image ObjMotion-net input
(``joint_full``, ``joint_no_gc_full``) from the same depth stage (reused with ``--keep``);
``tests/bench/bench_objmotion_oracle.py`` trains ObjMotion-net on this benchmark's data with
the exact depth in place of Depth-net's.

Ablations, each in a ``--work`` of its own: ``--lambda-hint 0`` trains without the stereo
hints (``L_hint``, :mod:`kitti_prep.train.hints`); ``--raw DRIVES FRAMES`` changes the training
split's size; ``--joint-steps N`` the joint stages' length.

A schedule experiment: ``--depth-lr 1e-3 --depth-halve-at 0.6 0.8 --depth-only`` (in its own
``--work``, or ``--keep`` retrains the main run's depth stage with it); ``--ema-decay 0`` gives
the last step's weights instead of the average.

``--keep`` reuses the data and runs already in ``--work`` when everything that made them is
unchanged: each records its inputs (``NAME_bench_inputs.json`` beside a split's data: split,
seed, counts, size and a sha256 of the package's sources but :data:`NOT_DATA`;
``bench_inputs.json`` in a run folder: stage, steps, network, batch, the whole
``TrainConfig`` with its defaults, a sha256 of ``kitti_prep/train``'s sources, the data's
record and the sha256 of the initial checkpoint). So a figure can be recomputed after
a change of the evaluation alone, and a changed configuration retrains what it changes. Wall
times of each part are reported (``seconds``).

Data already in ``--work`` that must be remade (no ``--keep``, or made from other inputs, e.g.
by another ``--config``) is deleted only with ``--overwrite``; without it the run stops at once
naming the folders and what differs. A run folder that is retrained is replaced with a line on
stderr saying why.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from dataclasses import replace
from pathlib import Path

CONFIGS = {
    # size: the shards' image size (the build's resize stage); steps: depth stage, joint stage;
    # data: (sequences, frames) per split. Whole images, no crop: a crop hides where a pixel
    # sits in the image, and the ground plane's disparity is mostly a function of the row.
    # depth_lr, depth_halve_at: the depth stage's Adam rate and the fractions of its steps after
    # which it is halved (monodepth's 30 and 40 of 50 epochs); None: the trainer's default rate.
    # The CPU schedule is about 1/30 of the paper's steps, so it takes 3 times the paper's rate.
    # ema_decay: the moving average of the weights (train --ema-decay) in every stage, which
    # the rows evaluate (0: none, the last step's weights). obj_input: ObjMotion-net's input in
    # the joint stages (train --obj-input).
    # raw: drives of 12 frames. A synthetic world lasts as long as its frames (plus a second),
    # and its events (the ego stopping behind a car, cars pulling out or crossing) are timed
    # within it. The evaluation scenes are frames 9-11 of 12-frame worlds; drives of 12 frames
    # are the same worlds, so their triplets hold every phase the evaluation sees. 4-frame
    # drives hold only the first 0.3 s of 1.3 s worlds: none of their frames has objects
    # nearer than 4 m on over 20 % of its pixels, as 9 % of the evaluation scenes have.
    "cpu": {"encoder": "resnet18", "base_width": 32, "size": (96, 320), "crop": None,
            "batch": 2, "depth_steps": 4500, "joint_steps": 900, "raw": (128, 12),
            "flow": (16, 3), "tracking": (2, 20), "threads": 2,
            "depth_lr": 3e-4, "depth_halve_at": (0.6, 0.8), "ema_decay": 0.999,
            "obj_input": "crop", "disparity_maps": 2, "multiview": (64, 5),
            "objmotion_steps": 600},
    "gpu": {"encoder": "resnet50", "base_width": 64, "size": (192, 640), "crop": None,
            "batch": 2, "depth_steps": 20000, "joint_steps": 4000, "raw": (60, 12),
            "flow": (40, 3), "tracking": (4, 40), "threads": 8,
            "depth_lr": None, "depth_halve_at": (0.6, 0.8), "ema_decay": 0.999,
            "obj_input": "crop", "disparity_maps": 2, "multiview": (200, 5),
            "objmotion_steps": 4000},
    # a smoke test of the chain itself (a few minutes): nothing is expected to be learned
    "smoke": {"encoder": "resnet18", "base_width": 8, "size": (64, 192), "crop": None,
              "batch": 2, "depth_steps": 8, "joint_steps": 4, "raw": (1, 6), "flow": (2, 3),
              "tracking": (1, 6), "threads": 2, "depth_lr": None, "depth_halve_at": (),
              "ema_decay": 0.0, "obj_input": "crop", "disparity_maps": 2, "multiview": (2, 5),
              "objmotion_steps": 4},
}
SPLITS = {"raw": "raw", "flow": "flow2015", "tracking": "tracking"}
SEED_OFFSETS = {"raw": 0, "flow": 1, "tracking": 2, "multiview": 3}
"""Each split's synthesiser seed is ``4 * data_seed + offset`` (``--data-seed``; 0 gives the
seeds 0, 1, 2 of the benchmark's figures, and 3 for the third stage's multi-view scenes), so
every data seed draws four unrelated sets of worlds."""


def split_seed(name: str, cfg: dict) -> int:
    """The synthesiser seed of split ``name`` under the configuration's ``data_seed``."""
    return 4 * int(cfg.get("data_seed", 0)) + SEED_OFFSETS[name]


INPUTS_FILE = "bench_inputs.json"


def recorded(path: Path, inputs: dict) -> bool:
    """Whether the record ``path`` says its result was made from exactly ``inputs``."""
    try:  # compared as JSON, where a tuple is a list
        return json.loads(path.read_text()) == json.loads(json.dumps(inputs))
    except (OSError, ValueError):
        return False


def record(path: Path, inputs: dict) -> None:
    """Write the inputs of a result once it is complete."""
    path.write_text(json.dumps(inputs, indent=1, sort_keys=True))


def file_sha256(path: Path) -> str:
    import hashlib

    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


PACKAGE = Path(__file__).resolve().parents[2] / "kitti_prep"


NOT_DATA = ("train", "commands", "evaluate", "plots", "cli.py", "__main__.py")
"""Parts of the package that do not make the benchmark's data (the command line, which the
benchmark does not call, and what only reads the data)."""


NOT_TRAINING = ("train/predict.py",)
"""Parts of ``kitti_prep/train`` that do not make a run's weights (predictions are made afresh
by every :func:`evaluate`)."""


def source_sha256(trainer: bool) -> str:
    """sha256 over the package's Python sources: the trainer's (``kitti_prep/train`` but
    :data:`NOT_TRAINING`) when ``trainer``, else what makes the data (synthesiser, build,
    readers: all but :data:`NOT_DATA`)."""
    import hashlib

    h = hashlib.sha256()
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE)
        if ((rel.parts[0] == "train" and rel.as_posix() not in NOT_TRAINING) if trainer
                else rel.parts[0] not in NOT_DATA):
            h.update(str(rel).encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def data_inputs(name: str, cfg: dict) -> dict:
    """What makes one split's data: split, seed, counts, image size and the package's sources
    that make data (:func:`source_sha256`)."""
    n_seq, n_frames = cfg[name]
    split = "flow2015_multiview" if name == "multiview" else SPLITS[name]
    return {"split": split, "seed": split_seed(name, cfg), "sequences": n_seq,
            "frames": n_frames, "size": list(cfg["size"]),
            "source_sha256": source_sha256(trainer=False)}


def differences(path: Path, inputs: dict) -> str:
    """What differs between the record ``path`` and ``inputs``, in words."""
    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError):
        return f"no record {path.name} of the inputs that made it"
    new = json.loads(json.dumps(inputs))
    changed = [k for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]
    return "made from other inputs: " + ", ".join(
        "the package's sources changed" if k.endswith("sha256") else
        f"{k} {old.get(k)} there, {new.get(k)} now" for k in changed)


def clear_data(folders: list[Path], why: str, overwrite: bool) -> None:
    """Delete the existing ones of ``folders`` (data an earlier run made) to remake them: with
    ``overwrite``, saying so on stderr; without it, refuse (SystemExit naming them and why)."""
    there = [f for f in folders if f.exists()]
    if not there:
        return
    names = " and ".join(str(f) for f in there)
    if not overwrite:
        raise SystemExit(f"bench: {names} already exist ({why}); not deleting them: pass the "
                         "--config that made them with --keep to reuse them, --overwrite to "
                         "replace them, or another --work")
    print(f"bench: replacing {names} ({why})", file=sys.stderr, flush=True)
    for folder in there:
        shutil.rmtree(folder)


def make_data(work: Path, cfg: dict, keep: bool, overwrite: bool = False) -> dict[str, Path]:
    """Synthesise and build the three splits (both with ``cfg["threads"]`` worker processes:
    the same trees and shards, sooner); returns their shard folders and roots.

    With ``keep``, a split whose record says it was made from the same inputs is reused. Data
    that must be remade is deleted only with ``overwrite`` (SystemExit otherwise, naming the
    folders and what differs), so a benchmark never removes another run's data unasked."""
    from kitti_prep.build.builder import build
    from kitti_prep.stages.pipeline_config import load_pipeline
    from kitti_prep.synth import generate

    paths = {}
    for name, split in SPLITS.items():
        root, shards = work / f"{name}_tree", work / f"{name}_shards"
        paths[f"{name}_root"], paths[f"{name}_shards"] = root, shards
        inputs = data_inputs(name, cfg)
        stamp = work / f"{name}_{INPUTS_FILE}"
        complete = (shards / "manifest.json").exists()
        if keep and complete and recorded(stamp, inputs):
            continue
        why = ("--keep not given" if not keep else
               "no manifest.json: unfinished" if not complete else differences(stamp, inputs))
        clear_data([root, shards], why, overwrite)
        kwargs = {"testing": 1} if split == "flow2015" else {}
        generate(split, root, seed=inputs["seed"], sequences=inputs["sequences"],
                 frames=inputs["frames"], workers=cfg["threads"], **kwargs)
        config = load_pipeline(split).with_stage_params("resize", size=list(cfg["size"]))
        build(config, root, shards, masks=root / "masks.json", workers=cfg["threads"])
        record(stamp, inputs)
    return paths


def make_multiview(work: Path, cfg: dict, keep: bool, overwrite: bool = False) -> dict[str, Path]:
    """The third stage's training data: ``synth --split flow2015`` with ``cfg["multiview"][0]``
    testing scenes (frames 08-12 of worlds unlike the evaluation's: seed
    :func:`split_seed` ``"multiview"``) built as the ``flow2015_multiview`` split (the testing
    subset only), as the paper fine-tunes ObjMotion-net on KITTI's multi-view testing scenes.
    Reuse and deletion as :func:`make_data`."""
    from kitti_prep.build.builder import build
    from kitti_prep.stages.pipeline_config import load_pipeline
    from kitti_prep.synth import generate

    root, shards = work / "multiview_tree", work / "multiview_shards"
    inputs = data_inputs("multiview", cfg)
    stamp = work / f"multiview_{INPUTS_FILE}"
    complete = (shards / "manifest.json").exists()
    if not (keep and complete and recorded(stamp, inputs)):
        why = ("--keep not given" if not keep else
               "no manifest.json: unfinished" if not complete else differences(stamp, inputs))
        clear_data([root, shards], why, overwrite)
        generate("flow2015", root, seed=inputs["seed"], sequences=1, frames=inputs["frames"],
                 testing=inputs["sequences"], workers=cfg["threads"])
        config = load_pipeline("flow2015_multiview").with_stage_params(
            "resize", size=list(cfg["size"]))
        build(config, root, shards, masks=root / "masks.json", workers=cfg["threads"])
        record(stamp, inputs)
    return {"multiview_root": root, "multiview_shards": shards}


def save_untrained(path: Path, model) -> None:
    """A checkpoint of freshly initialised networks (the "untrained" row), seeded 0 as every
    run of this benchmark starts (the tests' helper)."""
    from tests.train.train_scene import save_untrained as save

    save(path, model, seed=0)


def run_inputs(cfg: dict, stage: str, steps: int, init: Path | None, device: str, flip: str,
               overrides: dict):
    """A stage's ``TrainConfig`` and the record of everything that makes its run (the depth
    stage's ObjMotion-net is never trained, so its ``obj_input`` is the default whatever
    ``--obj-input`` says, and one depth run serves both inputs)."""
    from kitti_prep.train import ModelConfig, TrainConfig
    from kitti_prep.train.loop import _jsonable

    model = ModelConfig(cfg["encoder"], cfg["base_width"], disparity_maps=cfg["disparity_maps"])
    if stage != "depth":
        model = replace(model, obj_input=cfg["obj_input"])
    tc = TrainConfig(stage=stage, steps=steps, batch=cfg["batch"], save_every=max(1, steps // 4),
                     device=device, model=model, **overrides)
    inputs = {"stage": stage, "steps": steps, "encoder": cfg["encoder"],
              "base_width": cfg["base_width"], "batch": cfg["batch"], "crop": cfg["crop"],
              "flip": flip, "overrides": overrides, "train_config": _jsonable(tc),
              "trainer_sha256": source_sha256(trainer=True),
              "init_sha256": file_sha256(init) if init else None,
              "data": data_inputs("multiview" if stage == "objmotion" else "raw", cfg)}
    return tc, inputs


def run_stage(work: Path, name: str, paths: dict, cfg: dict, stage: str, steps: int,
              init: Path | None, keep: bool, device: str, **overrides) -> Path:
    """Train one stage (checkpoints at 1/4, 1/2, end) and return its run folder."""
    from kitti_prep.train import TripletDataset, train

    run = work / name
    flip = "swap" if stage == "depth" else "mirror"
    tc, inputs = run_inputs(cfg, stage, steps, init, device, flip, overrides)
    if keep and (run / f"checkpoint-{steps}.pt").exists() and recorded(run / INPUTS_FILE, inputs):
        return run
    if run.exists():
        print(f"bench: retraining {run} (" + ("--keep not given" if not keep else
              differences(run / INPUTS_FILE, inputs)) + ")", file=sys.stderr, flush=True)
        shutil.rmtree(run)
    shards = paths["multiview_shards" if stage == "objmotion" else "raw_shards"]
    data = TripletDataset(shards, flip=flip, crop=cfg["crop"], seed=0)
    train(data, run, tc, init=init, quiet=True)
    record(run / INPUTS_FILE, inputs)
    return run


def depth_schedule(cfg: dict) -> dict:
    """The depth stage's ``TrainConfig`` overrides: its learning rate (where the configuration
    sets one), the halving steps and :func:`every_stage`'s."""
    out = {"lr_halve_at": tuple(round(f * cfg["depth_steps"]) for f in cfg["depth_halve_at"])}
    if cfg["depth_lr"] is not None:
        out["lr_depth"] = cfg["depth_lr"]
    return out | every_stage(cfg)


LOSS_SWITCHES = ("lambda_hint", "instance_stereo", "instance_depth", "min_reprojection")
"""``TrainConfig`` fields that the benchmark's options of the same names set in every stage
(unset: the trainer's defaults)."""


def every_stage(cfg: dict) -> dict:
    """``TrainConfig`` overrides of every stage: the weight average where one is set, and
    each of :data:`LOSS_SWITCHES` that an option sets."""
    out = {"ema_decay": cfg["ema_decay"]} if cfg["ema_decay"] else {}
    for key in LOSS_SWITCHES:
        if cfg.get(key) is not None:
            out[key] = cfg[key]
    return out


def ego_only(pred: Path, out: Path) -> Path:
    """A copy of ``pred`` whose instance motions are the ego-motion (object motion = I)."""
    import h5py
    import numpy as np

    shutil.copyfile(pred, out)
    with h5py.File(out, "r+") as f:
        T = f["T_src_tgt"][...]  # (N, 2, 4, 4)
        m = f["pseudo_motion"].shape[1]
        f["pseudo_motion"][...] = np.repeat(T[:, None], m, axis=1)
        f["obj_motion"][...] = np.broadcast_to(np.eye(4, dtype=np.float32), f["obj_motion"].shape)
    return out


def evaluate(ckpt: Path, paths: dict, tag: str, device: str, ego: bool = False) -> dict:
    """Scene flow, depth and box metrics of one checkpoint (or its ego-motion-only variant);
    ``post_processed``: D1 and the depth metrics again with ``predict --post-process``."""
    from kitti_prep.evaluate.benchmark import evaluate_boxes, evaluate_depth, evaluate_outliers
    from kitti_prep.train import predict

    out = {}
    preds = {}
    for split in ("flow", "tracking"):
        p = ckpt.parent / f"preds-{split}-{ckpt.stem}.h5"
        predict(ckpt, paths[f"{split}_shards"], p, device=device, quiet=True)
        preds[split] = ego_only(p, p.with_name(p.stem + "-ego.h5")) if ego else p
    sf = evaluate_outliers("sceneflow", paths["flow_root"], pred_file=preds["flow"])
    out["sceneflow"] = {m: {g: round(v[g], 2) for g in ("bg", "fg", "all")}
                        for m, v in sf["metrics"].items()}
    dep = evaluate_depth(paths["flow_root"], pred_file=preds["flow"])
    out["depth"] = {k: round(float(dep[k]), 4) for k in ("abs_rel", "sq_rel", "rmse", "rmse_log",
                                                          "a1", "a2", "a3")}
    out["depth_by_range"] = depth_by_range(preds["flow"], paths["flow_root"])
    out["near_objects"] = near_objects(preds["flow"], paths["flow_root"])
    out["eigen_style"] = eigen_style(preds["flow"], paths["flow_root"])
    pp = ckpt.parent / f"preds-flow-{ckpt.stem}-pp.h5"
    predict(ckpt, paths["flow_shards"], pp, device=device, post_process=True, quiet=True)
    d1 = evaluate_outliers("disparity", paths["flow_root"], pred_file=pp)["metrics"]["D1"]
    dep_pp = evaluate_depth(paths["flow_root"], pred_file=pp)
    out["post_processed"] = {"D1": {g: round(d1[g], 2) for g in ("bg", "fg", "all")},
                             "depth": {k: round(float(dep_pp[k]), 4) for k in out["depth"]}}
    rows = []
    for label_file in sorted((paths["tracking_root"] / "training" / "label_02").glob("*.txt")):
        rows += evaluate_boxes(preds["tracking"], paths["tracking_root"], label_file.stem)["objects"]
    boxes = box_summary(rows)
    out["boxes"] = boxes
    out["tag"] = tag
    return out


def scored_scenes(preds, root: Path):
    """``(row, ground truth, frame)`` of each row of an open ``preds.h5`` of the evaluation split:
    the row index, the :class:`~kitti_prep.synth.groundtruth.SequenceGT` of its scene in the
    synthetic tree ``root`` and its frame number."""
    from kitti_prep.synth.groundtruth import SequenceGT

    for i, key in enumerate(preds["key"][...]):
        seq, frame = (key.decode() if isinstance(key, bytes) else str(key)).split("/")
        yield i, SequenceGT(root / "synth_gt" / "flow2015" / seq), int(frame)


RANGES_M = (0.0, 4.0, 8.0, 15.0, 30.0, 80.0)


def depth_by_range(pred_file: Path, root: Path) -> dict:
    """Abs rel of the predicted depth against the synthesiser's exact dense depth, split into
    objects (cars, buses, trucks, persons) and the rest and into GT ranges (:data:`RANGES_M`,
    metres): where the error of ``evaluate depth`` comes from. Per part: pixels and abs rel."""
    import h5py
    import numpy as np

    from kitti_prep.evaluate.depth import MAX_DEPTH, MIN_DEPTH

    sums: dict = {}
    with h5py.File(pred_file, "r") as f:
        for i, gt, frame in scored_scenes(f, root):
            depth, objects = gt.depth(frame), gt.object_ids(frame) > 0
            pred = np.clip(f["depth"][i], MIN_DEPTH, MAX_DEPTH)
            valid = np.isfinite(depth) & (depth > MIN_DEPTH) & (depth < MAX_DEPTH)
            err = np.abs(pred - depth) / np.where(valid, depth, 1.0)
            for part, sel in (("objects", objects), ("rest", ~objects)):
                for lo, hi in zip(RANGES_M[:-1], RANGES_M[1:]):
                    m = valid & sel & (depth >= lo) & (depth < hi)
                    n, e = sums.get((part, lo, hi), (0, 0.0))
                    sums[(part, lo, hi)] = (n + int(m.sum()), e + float(err[m].sum()))
    total = sum(n for n, _ in sums.values())
    return {f"{part} {lo:g}-{hi:g} m": {"pixels": n, "share": round(n / total, 4),
                                        "abs_rel": round(e / n, 4) if n else None,
                                        "abs_rel_part": round(e / total, 4)}
            for (part, lo, hi), (n, e) in sums.items()}


def eigen_style(pred_file: Path, root: Path) -> dict:
    """The seven depth metrics as the Eigen split reports them (``evaluate depth --split
    eigen``: Garg crop, the 1e-3..80 m caps on GT and prediction, per-image averages, no
    scaling), against the synthesiser's exact dense depth of each evaluation scene in place of
    projected velodyne points (the synthetic scene flow scenes have no scans)."""
    import h5py
    import numpy as np

    from kitti_prep.evaluate.depth import MAX_DEPTH, MIN_DEPTH, METRICS, DepthAccumulator

    acc = DepthAccumulator(MIN_DEPTH, MAX_DEPTH, False, gt_caps=True, garg_crop=True)
    with h5py.File(pred_file, "r") as f:
        for i, gt, frame in scored_scenes(f, root):
            depth = gt.depth(frame)
            h, w = depth.shape
            valid = np.isfinite(depth)
            acc.add(np.where(valid, depth, 0.0), valid, f["depth"][i][:h, :w])
    result = acc.result()
    return {k: round(float(result[k]), 4) for k in METRICS} | {"images": result["images"]}


NEAR_M = 10.0


def near_objects(pred_file: Path, root: Path, max_m: float = NEAR_M) -> dict:
    """D1 and abs rel on the object pixels (cars, buses, trucks, persons) nearer than ``max_m``
    metres, against the synthesiser's exact dense depth and disparity at the native size:
    the vehicles whose depth matters most for their motion, apart from the far ones."""
    import h5py
    import numpy as np

    from kitti_prep.evaluate.depth import MAX_DEPTH, MIN_DEPTH

    n = outliers = 0
    err = 0.0
    with h5py.File(pred_file, "r") as f:
        for i, gt, frame in scored_scenes(f, root):
            depth = gt.depth(frame)
            disp, _ = gt.disparity(frame)
            h, w = depth.shape
            sel = (gt.object_ids(frame) > 0) & np.isfinite(depth) & (depth < max_m)
            pred_depth = np.clip(f["depth"][i][:h, :w], MIN_DEPTH, MAX_DEPTH)[sel]
            d_err = np.abs(f["disp"][i][:h, :w][sel] - disp[sel])
            n += int(sel.sum())
            outliers += int(((d_err > 3.0) & (d_err > 0.05 * disp[sel])).sum())
            err += float((np.abs(pred_depth - depth[sel]) / depth[sel]).sum())
    return {"max_m": max_m, "pixels": n, "D1": round(100.0 * outliers / n, 2) if n else None,
            "abs_rel": round(err / n, 4) if n else None}


def checkpoint_steps(run: Path) -> list[int]:
    """Steps of a run folder's ``checkpoint-STEP.pt`` history, ascending."""
    return sorted(int(p.stem.split("-")[1]) for p in run.glob("checkpoint-*.pt"))


def depth_rows(untrained: Path, depth: Path, paths: dict, device: str) -> list[dict]:
    """Rows of the untrained net and of each depth-stage checkpoint."""
    return [evaluate(untrained, paths, "untrained", device)] + [
        evaluate(depth / f"checkpoint-{s}.pt", paths, f"depth@{s}", device)
        for s in checkpoint_steps(depth)]


def box_summary(rows: list[dict]) -> dict:
    """Mean IoUs over all matched objects and over the moving ones."""
    import numpy as np

    from kitti_prep.evaluate.box_motion import MOVING_MIN_M

    def mean(sel, key):
        vals = [r[key] for r in sel if r.get(key) is not None]
        return round(float(np.mean(vals)), 4) if vals else None

    moving = [r for r in rows if (r.get("own_motion_m") or 0.0) >= MOVING_MIN_M]
    parked = [r for r in rows if r.get("own_motion_m") is not None
              and r["own_motion_m"] < MOVING_MIN_M]
    return {"objects": len(rows), "moving_objects": len(moving), "parked_objects": len(parked),
            "bev_iou": mean(rows, "bev_iou"), "iou_3d": mean(rows, "iou_3d"),
            "moving_bev_iou": mean(moving, "bev_iou"), "moving_iou_3d": mean(moving, "iou_3d"),
            "parked_bev_iou": mean(parked, "bev_iou"), "parked_iou_3d": mean(parked, "iou_3d"),
            "parked_ego_bev_iou": mean(parked, "static_bev_iou"),
            "ego_bev_iou": mean(rows, "static_bev_iou"), "ego_iou_3d": mean(rows, "static_iou_3d"),
            "moving_ego_bev_iou": mean(moving, "static_bev_iou"),
            "moving_ego_iou_3d": mean(moving, "static_iou_3d")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", choices=sorted(CONFIGS), default="cpu")
    ap.add_argument("--work", default=None, help="working folder (default: a temporary one)")
    ap.add_argument("--keep", action="store_true", help="reuse data and finished runs in --work")
    ap.add_argument("--overwrite", action="store_true",
                    help="replace data in --work made from other inputs (refused otherwise)")
    ap.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    ap.add_argument("--threads", type=int, help="torch CPU threads (default: the config's)")
    ap.add_argument("--depth-lr", type=float,
                    help="the depth stage's Adam rate instead of the configuration's")
    ap.add_argument("--depth-halve-at", type=float, nargs="*", metavar="FRACTION",
                    help="fractions of the depth steps after which its rate halves instead of "
                         "the configuration's (none: constant)")
    ap.add_argument("--ema-decay", type=float, metavar="D",
                    help="a moving average of the weights in every stage (train --ema-decay) "
                         "instead of the configuration's")
    ap.add_argument("--obj-input", choices=("crop", "full"),
                    help="ObjMotion-net's input in the joint stages (train --obj-input) "
                         "instead of the configuration's; another input trains them in "
                         "joint_INPUT, joint_no_gc_INPUT beside the configuration's, from the "
                         "same depth stage")
    ap.add_argument("--disparity-maps", type=int, choices=(1, 2),
                    help="Depth-net's maps (train --disparity-maps) instead of the "
                         "configuration's; in a --work of its own (with --keep it would retrain "
                         "the main run's stages)")
    ap.add_argument("--lambda-hint", type=float, metavar="W",
                    help="L_hint's weight in the depth and joint stages (train --lambda-hint) "
                         "instead of the trainer's default 1; 0: without stereo hints (in a "
                         "--work of its own)")
    ap.add_argument("--instance-stereo", choices=("pooled", "separate"),
                    help="train --instance-stereo in every stage (default: the trainer's, "
                         "pooled)")
    ap.add_argument("--instance-depth", choices=("detached", "joint", "photometric"),
                    help="train --instance-depth in the joint stages (default: the trainer's, "
                         "detached)")
    ap.add_argument("--min-reprojection", action="store_true", default=None,
                    help="train --min-reprojection in the joint stages")
    ap.add_argument("--raw", type=int, nargs=2, metavar=("DRIVES", "FRAMES"),
                    help="the training split's drives and frames per drive instead of the "
                         "configuration's (in a --work of its own)")
    ap.add_argument("--joint-steps", type=int, metavar="N",
                    help="the joint stages' steps instead of the configuration's")
    ap.add_argument("--objmotion-steps", type=int, metavar="N",
                    help="the third stage's steps (train --stage objmotion on the multi-view "
                         "testing scenes, Depth-net frozen) instead of the configuration's; "
                         "0: no third stage")
    ap.add_argument("--data-seed", type=int, default=0, metavar="K",
                    help="draw every split's worlds from seeds 4K .. 4K+3 (0: the seeds of the "
                         "README's figures; another K in a --work of its own)")
    ap.add_argument("--depth-only", action="store_true",
                    help="stop after the depth stage's rows (for a schedule experiment)")
    args = ap.parse_args(argv)
    cfg = dict(CONFIGS[args.config])
    suffix = ""
    if args.obj_input is not None and args.obj_input != cfg["obj_input"]:
        cfg["obj_input"], suffix = args.obj_input, f"_{args.obj_input}"
    for key, value in (("depth_lr", args.depth_lr), ("depth_halve_at", args.depth_halve_at),
                       ("ema_decay", args.ema_decay), ("disparity_maps", args.disparity_maps),
                       ("lambda_hint", args.lambda_hint), ("raw", args.raw),
                       ("instance_stereo", args.instance_stereo),
                       ("instance_depth", args.instance_depth),
                       ("min_reprojection", args.min_reprojection),
                       ("joint_steps", args.joint_steps),
                       ("objmotion_steps", args.objmotion_steps), ("data_seed", args.data_seed)):
        if value is not None:
            cfg[key] = tuple(value) if isinstance(value, list) else value
    os.environ.setdefault("OMP_NUM_THREADS", str(args.threads or cfg["threads"]))
    import torch

    torch.set_num_threads(args.threads or cfg["threads"])
    from kitti_prep.train import ModelConfig

    work = Path(args.work or "/tmp/kitti_prep_bench_learning")
    work.mkdir(parents=True, exist_ok=True)
    seconds = {}
    t = time.time()
    paths = make_data(work, cfg, args.keep, args.overwrite)
    seconds["data"] = round(time.time() - t, 1)

    t = time.time()
    depth = run_stage(work, "depth", paths, cfg, "depth", cfg["depth_steps"], None, args.keep,
                      args.device, **depth_schedule(cfg))
    seconds["train_depth"] = round(time.time() - t, 1)
    untrained = work / "untrained" / "checkpoint-0.pt"
    shutil.rmtree(untrained.parent, ignore_errors=True)  # its predictions belong to the old net
    save_untrained(untrained, ModelConfig(cfg["encoder"], cfg["base_width"],
                                          disparity_maps=cfg["disparity_maps"]))
    last_depth = depth / f"checkpoint-{cfg['depth_steps']}.pt"
    if args.depth_only:
        print(json.dumps({"config": args.config, "settings": cfg, "device": args.device,
                          "seconds": seconds, "rows": depth_rows(untrained, depth, paths,
                                                                 args.device)}, indent=1))
        return 0
    t = time.time()
    joint = run_stage(work, "joint" + suffix, paths, cfg, "joint", cfg["joint_steps"],
                      last_depth, args.keep, args.device, **every_stage(cfg))
    seconds["train_joint"] = round(time.time() - t, 1)
    t = time.time()
    no_gc = run_stage(work, "joint_no_gc" + suffix, paths, cfg, "joint", cfg["joint_steps"],
                      last_depth, args.keep, args.device, lambda_gc=0.0, **every_stage(cfg))
    seconds["train_joint_no_gc"] = round(time.time() - t, 1)
    last_joint = joint / f"checkpoint-{cfg['joint_steps']}.pt"
    third = None
    if cfg["objmotion_steps"] > 0:
        t = time.time()
        paths |= make_multiview(work, cfg, args.keep, args.overwrite)
        seconds["data_multiview"] = round(time.time() - t, 1)
        t = time.time()
        third = run_stage(work, "objmotion" + suffix, paths, cfg, "objmotion",
                          cfg["objmotion_steps"], last_joint, args.keep, args.device,
                          **every_stage(cfg))
        seconds["train_objmotion"] = round(time.time() - t, 1)

    t = time.time()
    rows = depth_rows(untrained, depth, paths, args.device)
    for s in checkpoint_steps(joint):
        rows.append(evaluate(joint / f"checkpoint-{s}.pt", paths, f"joint@{s}", args.device))
    for s in checkpoint_steps(third) if third is not None else ():
        rows.append(evaluate(third / f"checkpoint-{s}.pt", paths, f"objmotion@{s}", args.device))
    rows.append(evaluate(no_gc / f"checkpoint-{cfg['joint_steps']}.pt", paths,
                         f"joint_no_gc@{cfg['joint_steps']}", args.device))
    rows.append(evaluate(last_joint, paths, "ego-motion only", args.device, ego=True))
    seconds["evaluate"] = round(time.time() - t, 1)
    print(json.dumps({"config": args.config, "settings": {k: v for k, v in cfg.items()},
                      "device": args.device, "torch_threads": torch.get_num_threads(),
                      "seconds": seconds, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    sys.exit(main())
