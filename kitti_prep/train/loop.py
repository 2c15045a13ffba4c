"""The training loop: stage-wise Adam, checkpoints, bit-exact resume, a CSV of every loss term.

A run folder holds ``checkpoint.pt`` (the latest state, rewritten every ``save_every`` steps and
at the end), ``checkpoint-STEP.pt`` (the same state kept at each of those steps, the run's
history), ``log.csv`` (one row per step: step, every loss term of :data:`LOSS_TERMS` (empty
where the stage does not compute it), the instance count, the learning rates; flushed every
:data:`LOG_FLUSH_EVERY` steps, so it can be followed while the run goes on) and
``config.json`` (the run's settings). Resuming reloads networks, optimiser, RNG states and step
and continues the same sample stream (:class:`~kitti_prep.train.data.StepSampler`), so on CPU
``N`` steps in one go and ``k`` steps plus a resume to ``N`` give identical weights.

With ``TrainConfig.ema_decay`` > 0 a checkpoint also holds the moving average of the weights
(:mod:`kitti_prep.train.ema`), and the average is what :func:`load_networks` (so ``predict``)
and ``init`` take; a resumed run continues the raw weights and the average both.
"""

from __future__ import annotations

from collections.abc import Collection
import csv
from dataclasses import asdict, dataclass, replace
import json
import os
from pathlib import Path

import torch
from torch.utils.data import DataLoader, Dataset

from kitti_prep.errors import CheckpointError, ConfigError
from kitti_prep.train import distributed as ddp
from kitti_prep.train.checkpoint import load_checkpoint, rng_state, save_checkpoint, set_rng_state
from kitti_prep.train.data import StepSampler
from kitti_prep.train.depth_net import DepthNet
from kitti_prep.train.distributed import Context, RankSampler
from kitti_prep.train.ema import WeightAverage
from kitti_prep.train.loss_weights import LOSS_TERMS, LossWeights, stage_weights
from kitti_prep.train.objective import forward_losses
from kitti_prep.train.objmotion_net import ObjMotionNet
from kitti_prep.train.run_config import ModelConfig, TrainConfig, TrainResult


LOG_FLUSH_EVERY = 10
CSV_COLUMNS = ("step",) + LOSS_TERMS + ("instances", "lr_depth", "lr_objmotion")


def build_optimizer(cfg: TrainConfig, depth_net: DepthNet,
                    obj_net: ObjMotionNet) -> torch.optim.Adam:
    """Adam over the networks that ``cfg.stage`` trains, one named parameter group each.

    Args:
        cfg: run settings (``stage``, ``lr_depth``, ``lr_objmotion``, ``betas``).
        depth_net, obj_net: the two networks.

    Returns:
        An Adam optimiser with a group ``"depth"`` (stages depth and joint, lr ``cfg.lr_depth``)
        and/or ``"objmotion"`` (stages joint and objmotion, lr ``cfg.lr_objmotion``); the CSV log
        reads the learning rates by these names.
    """
    groups = []
    if cfg.stage in ("depth", "joint"):
        groups.append({"params": list(depth_net.parameters()), "lr": cfg.lr_depth, "name": "depth"})
    if cfg.stage in ("joint", "objmotion"):
        groups.append({"params": list(obj_net.parameters()), "lr": cfg.lr_objmotion,
                       "name": "objmotion"})
    return torch.optim.Adam(groups, betas=tuple(cfg.betas))


def learning_rate_factor(step: int, halve_at: tuple[int, ...]) -> float:
    """Factor of the base learning rates for the step that follows ``step`` steps done.

    Args:
        step: steps done before this one (0 for the first).
        halve_at: steps; the factor halves once for each ``s`` with ``step >= s``.

    Returns:
        ``0.5 ** k``, 1.0 with an empty ``halve_at``.
    """
    return 0.5 ** sum(step >= s for s in halve_at)


def _set_learning_rates(opt: torch.optim.Optimizer, cfg: TrainConfig, step: int) -> None:
    """Set each group's rate to its base rate times :func:`learning_rate_factor` (a function
    of the step alone, so a resumed run follows the same schedule)."""
    factor = learning_rate_factor(step, tuple(cfg.lr_halve_at))
    base = {"depth": cfg.lr_depth, "objmotion": cfg.lr_objmotion}
    for g in opt.param_groups:
        g["lr"] = base[g["name"]] * factor


def _lr(opt: torch.optim.Optimizer, name: str) -> str:
    """Learning rate of the parameter group ``name`` as the log writes it ("" if absent)."""
    for g in opt.param_groups:
        if g.get("name") == name:
            return f"{g['lr']:.3g}"
    return ""


def load_networks(path: str | os.PathLike, device="cpu"):
    """Networks of a checkpoint, ready for inference: the averaged weights where the run kept
    an average (``ema_decay`` > 0), else the weights of its last step.

    Returns:
        ``(depth_net, obj_net, checkpoint_dict)``, both networks in eval mode on ``device``.

    Raises:
        CheckpointError: unreadable checkpoint or weights that do not fit its architecture.
    """
    ckpt = load_checkpoint(path, map_location=device)
    model = ModelConfig(**ckpt["model"])
    depth_net, obj_net = model.build()
    _load_weights(depth_net, obj_net, evaluated_weights(ckpt), path)
    return depth_net.to(device).eval(), obj_net.to(device).eval(), ckpt


def evaluated_weights(ckpt: dict) -> dict:
    """``{"depth_net", "objmotion_net"}`` state dicts that predictions and ``init`` use: the
    moving average (checkpoint key ``ema``) where the run kept one, else the last step's."""
    source = ckpt.get("ema") or ckpt
    return {"depth_net": source["depth_net"], "objmotion_net": source["objmotion_net"]}


def _load_weights(depth_net, obj_net, ckpt: dict, path) -> None:
    """Load a checkpoint's two state dicts (only Depth-net's where ``obj_net`` is None);
    weights of another architecture are one error."""
    try:
        depth_net.load_state_dict(ckpt["depth_net"])
        if obj_net is not None:
            obj_net.load_state_dict(ckpt["objmotion_net"])
    except RuntimeError as exc:
        raise CheckpointError(f"checkpoint {path}: weights do not fit the stored architecture "
                              f"(written by another kitti-prep version?): {exc}") from None


@dataclass
class _Run:
    """What the steps of one :func:`train` call share, set up once by :func:`_set_up`.

    Attributes:
        cfg: run settings (``cfg.model`` is the architecture actually trained).
        out: run folder; ``checkpoint`` is ``out/checkpoint.pt``.
        depth_net, obj_net: the networks, on ``device``, in the stage's train/eval modes.
        opt: the stage's optimiser (:func:`build_optimizer`).
        weights: the stage's loss weights.
        device: where batches go (``cuda:LOCAL_RANK`` or ``cpu``).
        ctx: this process's place in a distributed run.
        start: steps already done (0, or the resumed checkpoint's step).
        average: the moving average of the weights (``cfg.ema_decay`` > 0), or None.
    """

    cfg: TrainConfig
    out: Path
    depth_net: DepthNet
    obj_net: ObjMotionNet
    opt: torch.optim.Adam
    weights: LossWeights
    device: torch.device
    ctx: Context
    start: int
    average: WeightAverage | None = None

    @property
    def checkpoint(self) -> Path:
        """The latest checkpoint, ``out/checkpoint.pt``."""
        return self.out / "checkpoint.pt"

    @property
    def log(self) -> Path:
        """The CSV log, ``out/log.csv``."""
        return self.out / "log.csv"


def train(dataset: Dataset, out: str | os.PathLike, cfg: TrainConfig, *, resume: bool = False,
          init: str | os.PathLike | None = None, quiet: bool = False,
          on_checkpoint=None, chosen: Collection[str] = ()) -> TrainResult:
    """Train one stage on a dataset and write the run folder.

    Started by ``torchrun`` with ``WORLD_SIZE`` > 1, the run is data-parallel over the processes
    (:mod:`kitti_prep.train.distributed`): ``cfg.batch`` is the global batch, split evenly, and
    the result equals a one-process run. Only rank 0 writes files.

    Args:
        dataset: a map-style dataset of samples as :class:`~kitti_prep.train.data.TripletDataset`
            returns (it receives the ``(index, position)`` items of
            :class:`~kitti_prep.train.data.StepSampler`).
        out: run folder (created).
        cfg: run settings.
        resume: continue from ``out/checkpoint.pt`` (same stage and architecture).
        init: start the networks from this checkpoint's weights (not its optimiser or step);
            e.g. the ``joint`` stage from a ``depth`` run. Its architecture replaces
            ``cfg.model``, but for a ``depth``-stage checkpoint, whose ObjMotion-net was never
            trained: then ``cfg.model.obj_input`` stands and ObjMotion-net starts fresh.
        quiet: no progress bar.
        on_checkpoint: called with the run folder after each checkpoint is written (rank 0),
            e.g. to redraw the training curves.
        chosen: the fields of ``cfg.model`` that the caller set on purpose (the CLI: the
            architecture options given); a resumed or ``init`` checkpoint whose architecture
            differs in one of them is refused instead of silently followed.

    Returns:
        A :class:`TrainResult`.

    Raises:
        ConfigError: invalid settings, an empty dataset, ``out`` holding a checkpoint without
            ``resume``, or a ``chosen`` architecture field that the checkpoint contradicts.
            CheckpointError: a checkpoint that cannot be used.
    """
    out = Path(out)
    _check_request(dataset, out, cfg, resume, init)
    run = _set_up(out, cfg, resume, init, chosen)
    if run.ctx.main:
        _start_run_folder(run)
    loader = _loader(dataset, cfg, run.start, run.ctx, run.device)
    step, last = _run_steps(run, loader, quiet, on_checkpoint)
    if run.ctx.main and step == run.start and not run.checkpoint.exists():
        _save(run, step)  # nothing to do: keep the state
    return TrainResult(step=step, checkpoint=run.checkpoint, log=run.log, last=last)


def _check_request(dataset: Dataset, out: Path, cfg: TrainConfig, resume: bool, init) -> None:
    """Refuse a run that cannot start, before any work or any file is written.

    Raises:
        ConfigError: invalid ``cfg``, ``out`` holding a checkpoint without ``resume``,
            ``resume`` together with ``init``, or an empty dataset.
    """
    cfg.validate()
    if (out / "checkpoint.pt").exists() and not resume:
        raise ConfigError(f"run folder {out} already holds a checkpoint; pass --resume to continue "
                          "it or choose another --out")
    if resume and init is not None:
        raise ConfigError("--resume and --init exclude each other")
    if len(dataset) == 0:
        raise ConfigError("the dataset is empty: no triplets to train on")


def _set_up(out: Path, cfg: TrainConfig, resume: bool, init, chosen: Collection[str] = ()) -> _Run:
    """Join the process group, seed torch, build (or resume) networks and optimiser.

    The order is part of the bit-exact resume: ``torch.manual_seed(cfg.seed)`` before the
    networks are built, the saved RNG states restored after them.

    Args:
        out: run folder (read only here: ``out/checkpoint.pt`` when ``resume``).
        cfg: run settings; ``cfg.model`` is replaced by the architecture of the resumed or
            ``init`` checkpoint.
        resume: continue from ``out/checkpoint.pt``.
        init: checkpoint whose weights start a fresh run, or None.
        chosen: fields of ``cfg.model`` that the checkpoint must not contradict.

    Returns:
        The :class:`_Run`, networks in the stage's modes (:func:`_set_trainable`).

    Raises:
        CheckpointError: a checkpoint that is missing, unreadable or of another stage.
        ConfigError: a ``chosen`` field that the checkpoint's architecture contradicts.
    """
    ctx = ddp.init_from_env(cfg.device)
    device = torch.device(f"cuda:{ctx.local_rank}" if cfg.device == "cuda" else "cpu")
    torch.manual_seed(cfg.seed)
    ckpt_path = out / "checkpoint.pt"
    state = load_checkpoint(ckpt_path) if resume else None
    depth_net, obj_net = _build_networks(cfg, state, init, ckpt_path, chosen)
    if ctx.world > 1:
        ddp.sync_batchnorm(depth_net, cfg.device)
    depth_net.to(device)
    obj_net.to(device)
    opt = build_optimizer(cfg, depth_net, obj_net)
    start = 0
    if state is not None:
        opt.load_state_dict(state["optimizer"])
        set_rng_state(state["rng"])
        start = int(state["step"])
    weights = stage_weights(cfg.stage, cfg.lambda_disp, cfg.lambda_gc, cfg.gc_centre,
                            cfg.lambda_hint, cfg.instance_stereo, cfg.instance_depth,
                            cfg.min_reprojection)
    _set_trainable(depth_net, obj_net, cfg.stage)
    average = None
    if cfg.ema_decay > 0:
        average = WeightAverage({"depth_net": depth_net, "objmotion_net": obj_net}, cfg.ema_decay)
        if state is not None and state.get("ema"):
            average.load_state_dict(state["ema"])
    return _Run(cfg, out, depth_net, obj_net, opt, weights, device, ctx, start, average)


def _build_networks(cfg: TrainConfig, state: dict | None, init, ckpt_path: Path,
                    chosen: Collection[str] = ()):
    """Fresh, resumed (``state``, read from ``ckpt_path``) or ``init``-started networks.

    Returns:
        ``(depth_net, obj_net)`` on the CPU; ``cfg.model`` is set to their architecture.

    Raises:
        CheckpointError: ``state`` of another stage, an unreadable ``init`` or weights that do
            not fit. ConfigError: a ``chosen`` field of ``cfg.model`` that the checkpoint's
            architecture contradicts.
    """
    if state is not None:
        _check_chosen(cfg.model, ModelConfig(**state["model"]), chosen, "--resume", ckpt_path)
        if state["stage"] != cfg.stage:
            raise CheckpointError(f"checkpoint {ckpt_path} is of stage {state['stage']!r}, not "
                                  f"{cfg.stage!r}; resume with --stage {state['stage']}")
        cfg.model = ModelConfig(**state["model"])
    depth_net, obj_net = cfg.model.build()
    if cfg.encoder_weights and state is None and init is None:
        from kitti_prep.train.resnet import load_encoder_weights

        load_encoder_weights(depth_net.encoder, cfg.encoder_weights)
    source = state if state is not None else (load_checkpoint(init) if init is not None else None)
    if source is not None:
        model = ModelConfig(**source["model"])
        fresh_obj = state is None and source.get("stage") == "depth"  # never trained
        if fresh_obj:
            model = replace(model, obj_input=cfg.model.obj_input)
        if state is None:
            _check_chosen(cfg.model, model, chosen, "--init", init)
        if model != cfg.model:
            cfg.model = model
            depth_net, obj_net = cfg.model.build()
        if state is not None:  # a resume continues the raw weights
            _load_weights(depth_net, obj_net, state, ckpt_path)
        else:  # init: the weights its predictions use
            _load_weights(depth_net, None if fresh_obj else obj_net, evaluated_weights(source),
                          init)
    return depth_net, obj_net


def _check_chosen(asked: ModelConfig, held: ModelConfig, chosen: Collection[str], how: str,
                  path) -> None:
    """ConfigError when the checkpoint at ``path`` (started from with ``how``) has another value
    of a field in ``chosen`` than ``asked``; a checkpoint keeps its architecture."""
    for field_name in chosen:
        want, have = getattr(asked, field_name), getattr(held, field_name)
        if want != have:
            option = "--" + field_name.replace("_", "-")
            raise ConfigError(f"{option} {want} contradicts {how} {path}, whose networks have "
                              f"{option} {have}; drop {option} (a checkpoint keeps its "
                              "architecture) or train without the checkpoint")


def _set_trainable(depth_net: DepthNet, obj_net: ObjMotionNet, stage: str) -> None:
    """Train mode and gradients for the networks the stage trains: Depth-net is frozen (eval
    mode, no gradients) in ``objmotion``, ObjMotion-net in eval mode in ``depth``."""
    depth_net.train(stage != "objmotion")
    obj_net.train(stage != "depth")
    for p in depth_net.parameters():
        p.requires_grad_(stage != "objmotion")


def _start_run_folder(run: _Run) -> None:
    """Create the run folder, write ``config.json`` and drop log rows after ``run.start``."""
    run.out.mkdir(parents=True, exist_ok=True)
    (run.out / "config.json").write_text(json.dumps(
        {"train": _jsonable(run.cfg), "weights": run.weights.as_dict(), "processes": run.ctx.world},
        indent=2) + "\n")
    _truncate_log(run.log, run.start)


def _loader(dataset: Dataset, cfg: TrainConfig, start: int, ctx: Context,
            device: torch.device) -> DataLoader:
    """The run's sample stream from step ``start``: this rank's share of every global batch."""
    sampler = StepSampler(len(dataset), cfg.batch, cfg.steps, start, cfg.seed)
    if ctx.world > 1:
        sampler = RankSampler(sampler, cfg.batch, ctx)
    return DataLoader(dataset, batch_size=cfg.batch // ctx.world, sampler=sampler,
                      num_workers=cfg.workers, pin_memory=device.type == "cuda",
                      persistent_workers=False)


def _run_steps(run: _Run, loader: DataLoader, quiet: bool,
               on_checkpoint) -> tuple[int, dict[str, float]]:
    """Run the steps from ``run.start`` to ``cfg.steps``; log each, checkpoint when due.

    Args:
        run: the set-up run.
        loader: the sample stream (:func:`_loader`), one batch per step.
        quiet: no progress bar.
        on_checkpoint: called with the run folder after each checkpoint (rank 0), or None.

    Returns:
        ``(step, last)``: the steps done in total and the last step's loss terms (floats,
        averaged over the processes; empty when no step ran).
    """
    from tqdm import tqdm

    cfg, ctx = run.cfg, run.ctx
    bar = tqdm(total=cfg.steps, initial=run.start, disable=quiet or not ctx.main, unit="step",
               desc=f"train {cfg.stage}", dynamic_ncols=True)
    log = _Log(run.log) if ctx.main else None
    last: dict[str, float] = {}
    step = run.start
    try:
        for batch in loader:
            _set_learning_rates(run.opt, cfg, step)
            last, instances = _step(run, batch)
            step += 1
            bar.set_postfix(loss=f"{last['total']:.4f}", refresh=False)
            bar.update(1)
            if log is None:
                continue
            log.write(step, last, instances, run.opt)
            if step % cfg.save_every == 0 or step == cfg.steps:
                log.flush()
                _save(run, step, keep_history=True)
                if on_checkpoint is not None:
                    on_checkpoint(run.out)
    finally:
        bar.close()
        if log is not None:
            log.close()
    return step, last


def _step(run: _Run, batch: dict) -> tuple[dict[str, float], int]:
    """One optimisation step on this rank's part of a global batch.

    Args:
        run: the set-up run.
        batch: a collated batch of :class:`~kitti_prep.train.data.TripletDataset` samples.

    Returns:
        ``(terms, instances)``: the stage's loss terms (names of :data:`LOSS_TERMS`, floats,
        averaged over the processes) and the number of instances ObjMotion-net saw on this rank.
    """
    terms, extra = forward_losses(batch, run.depth_net, run.obj_net, run.cfg.stage, run.weights,
                                  run.device)
    run.opt.zero_grad(set_to_none=True)
    terms["total"].backward()
    ddp.average_gradients([run.depth_net, run.obj_net], run.ctx)
    run.opt.step()
    if run.average is not None:
        run.average.update()
    values = ddp.average_scalars({k: float(v.detach()) for k, v in terms.items()}, run.ctx)
    return values, len(extra.get("batch_index", ()))


class _Log:
    """``log.csv``: one row per step, flushed every :data:`LOG_FLUSH_EVERY` steps."""

    def __init__(self, path: Path):
        new = not path.exists()
        self.fh = open(path, "a", newline="")
        self.writer = csv.writer(self.fh)
        if new:
            self.writer.writerow(CSV_COLUMNS)

    def write(self, step: int, terms: dict[str, float], instances: int, opt) -> None:
        self.writer.writerow([step] + [f"{terms[k]:.9g}" if k in terms else "" for k in LOSS_TERMS]
                             + [instances, _lr(opt, "depth"), _lr(opt, "objmotion")])
        if step % LOG_FLUSH_EVERY == 0:
            self.fh.flush()

    def flush(self) -> None:
        self.fh.flush()

    def close(self) -> None:
        self.fh.close()


def _save(run: _Run, step: int, keep_history: bool = False) -> None:
    """Write ``checkpoint.pt`` (the state after ``step`` steps; module docstring of
    :mod:`kitti_prep.train.checkpoint`) and, with ``keep_history``, ``checkpoint-STEP.pt``."""
    cfg = run.cfg
    payload = {
        "step": step, "stage": cfg.stage, "model": asdict(cfg.model), "train": _jsonable(cfg),
        "depth_net": run.depth_net.state_dict(), "objmotion_net": run.obj_net.state_dict(),
        "optimizer": run.opt.state_dict(), "rng": rng_state(),
    }
    if run.average is not None:
        payload["ema"] = run.average.state_dict()
    save_checkpoint(run.checkpoint, payload)
    if keep_history:
        save_checkpoint(run.out / f"checkpoint-{step}.pt", payload)


def _truncate_log(path: Path, step: int) -> None:
    """Drop log rows after ``step`` (written after the last checkpoint of an interrupted run)."""
    if not path.exists():
        return
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    keep = [rows[0]] + [r for r in rows[1:] if r and int(r[0]) <= step]
    if len(keep) != len(rows):
        with open(path, "w", newline="") as fh:
            csv.writer(fh).writerows(keep)


def _jsonable(cfg: TrainConfig) -> dict:
    """``cfg`` as a JSON-able dict (``betas`` a list), as config.json and checkpoints store it."""
    d = asdict(cfg)
    d["betas"] = list(cfg.betas)
    d["lr_halve_at"] = [int(x) for x in cfg.lr_halve_at]
    return d
