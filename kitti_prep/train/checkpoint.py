"""Checkpoints of a training run: networks, optimiser, RNG states and step, written atomically.

A checkpoint is a ``torch.save`` dict loadable with ``weights_only=True``::

    format          "kitti-prep-checkpoint"
    version         5 (4, 3 and 2 are read too: their Depth-net predicted the left map only,
                    ``disparity_maps=1``; 3 and 2's ObjMotion-net saw the whole masked image,
                    ``obj_input="full"``; version 2's Depth-net had independent scale heads,
                    ``coarse_to_fine="none"``; version 1 predicted inverse depth and is refused)
    step            int, steps done
    stage           "depth" | "joint" | "objmotion"
    model           dict: encoder, base_width, obj_width, max_disparity, init_disparity,
                    coarse_to_fine, obj_input, disparity_maps
    train           dict: the TrainConfig of the run (JSON-able values)
    depth_net       state dict
    objmotion_net   state dict
    optimizer       state dict (absent in weight-only files)
    ema             optional (runs with ``ema_decay`` > 0): {"decay", "updates", "depth_net",
                    "objmotion_net"}, the moving average of the weights
                    (:mod:`kitti_prep.train.ema`), which predictions use
    rng             {"torch": ByteTensor, "cuda": [ByteTensor] or []}
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

from kitti_prep.errors import CheckpointError

FORMAT = "kitti-prep-checkpoint"
VERSION = 5
READABLE = (2, 3, 4, 5)


def save_checkpoint(path: str | os.PathLike, payload: dict) -> Path:
    """Write ``payload`` (see the module docstring) to ``path`` via a temporary file and rename.

    Returns:
        The final path.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(dict(payload, format=FORMAT, version=VERSION), tmp)
    os.replace(tmp, path)
    return path


def load_checkpoint(path: str | os.PathLike, map_location="cpu") -> dict:
    """Read a checkpoint written by :func:`save_checkpoint`.

    Raises:
        CheckpointError: missing file, not a torch file, or not a kitti-prep checkpoint of
            this version.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        data = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises many kinds for a bad file
        raise CheckpointError(f"checkpoint {path} cannot be read (truncated or not a torch "
                              f"file): {exc}") from exc
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CheckpointError(f"checkpoint {path} is not a kitti-prep checkpoint")
    if data.get("version") not in READABLE:
        raise CheckpointError(f"checkpoint {path} has version {data.get('version')}, this "
                              f"kitti-prep reads versions {', '.join(map(str, READABLE))}")
    if isinstance(data.get("model"), dict):
        if data["version"] == 2:
            data["model"].setdefault("coarse_to_fine", "none")
        if data["version"] <= 3:
            data["model"].setdefault("obj_input", "full")
        if data["version"] <= 4:
            data["model"].setdefault("disparity_maps", 1)
    return data


def rng_state() -> dict:
    """The torch RNG states (CPU and every CUDA device)."""
    cuda = torch.cuda.get_rng_state_all() if torch.cuda.is_available() else []
    return {"torch": torch.get_rng_state(), "cuda": cuda}


def set_rng_state(state: dict) -> None:
    """Restore states saved by :func:`rng_state`."""
    torch.set_rng_state(state["torch"])
    if state.get("cuda") and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
