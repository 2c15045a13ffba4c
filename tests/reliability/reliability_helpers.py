"""Helpers of the reliability tests: fake trees, the CLI in a subprocess, folder checks."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}


def cli_args(root: Path, out: Path, *extra: str, split: str | Path = "odometry") -> list[str]:
    """``kitti-prep build`` arguments for an odometry tree with ground-truth ego-motion."""
    return ["build", "--split", str(split), "--root", str(root), "--out", str(out),
            "--egomotion", "gt", "-q", *extra]


def cli_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "kitti_prep.cli", *args]


def run_cli(*args: str, env: dict | None = None,
            timeout: float = 120) -> subprocess.CompletedProcess:
    """Run the command line in a fresh process; returns the completed process (text)."""
    return subprocess.run(cli_command(*args), capture_output=True, text=True, timeout=timeout,
                          env={**ENV, **(env or {})}, cwd=REPO)


def output_files(out: Path) -> dict[str, bytes]:
    """The deterministic outputs of a build: the shards and manifest.json, by name."""
    names = sorted(p.name for p in out.glob("shard-*.h5")) + ["manifest.json"]
    return {name: (out / name).read_bytes() for name in names}


def leftovers(out: Path) -> list[str]:
    """Files a finished build must not leave behind: temporaries and the lock."""
    return sorted(p.name for p in out.iterdir() if p.name.endswith(".tmp") or p.name == ".lock")


def seed_created(reference: Path, out: Path) -> None:
    """Give ``out`` the creation stamp of ``reference`` (shards store it; see H-created-stamp)."""
    out.mkdir(parents=True, exist_ok=True)
    shutil.copy(reference / ".created", out / ".created")


def pipeline_toml(cfg: dict, frames_per_shard: int) -> str:
    """A pipeline TOML from ``PipelineConfig.to_dict()`` with another frames_per_shard."""
    import json

    lines = [f"name = {json.dumps(cfg['name'])}", f"reader = {json.dumps(cfg['reader'])}", ""]
    for stage in cfg["stages"]:
        lines.append("[[stages]]")
        lines += [f"{k} = {json.dumps(v)}" for k, v in stage.items()]
        lines.append("")
    shards = {**cfg["shards"], "frames_per_shard": frames_per_shard}
    lines.append("[shards]")
    lines += [f"{k} = {json.dumps(v)}" for k, v in shards.items() if v is not None]
    lines += ["", "[assign]"] + [f"{k} = {json.dumps(v)}" for k, v in cfg["assign"].items()]
    return "\n".join(lines) + "\n"


def make_raw_tree(root: Path, frames: int = 6, hw=(40, 120), seed: int = 0,
                  drive_number: int = 1) -> Path:
    """A raw tree with one drive (2011_09_26_drive_000N_sync, N = ``drive_number``) of ``frames``
    colour frames; call again on the same root to add another drive."""
    import numpy as np

    from ..fake_kitti import cam_to_cam
    from kitti_prep.io.calib import write_calib_file
    from kitti_prep.io.images import write_png
    from kitti_prep.io.poses import write_timestamps

    rng = np.random.default_rng(seed)
    date = root / "2011_09_26"
    drive = date / f"2011_09_26_drive_{drive_number:04d}_sync"
    write_calib_file(date / "calib_cam_to_cam.txt", cam_to_cam(hw))
    for cam in ("image_02", "image_03"):
        (drive / cam / "data").mkdir(parents=True)
        for i in range(frames):
            write_png(drive / cam / "data" / f"{i:010d}.png",
                      rng.integers(0, 256, (*hw, 3), dtype=np.uint8))
        write_timestamps(drive / cam / "timestamps.txt",
                         1317042145_000000000 + np.arange(frames, dtype=np.int64) * 103_000_000)
    return root


def write_masks(path: Path, root: Path, hw=(40, 120), declared_hw=None, bad=None) -> Path:
    """A COCO JSON with one box-shaped instance on every left image under ``root``.

    Args:
        declared_hw: image height/width written in ``images`` (default ``hw``).
        bad: None, or ``(file_name, segmentation)`` replacing that image's segmentation.
    """
    import json

    import numpy as np

    from kitti_prep.instances.segmentation import encode_mask

    files = sorted(p.relative_to(root).as_posix() for p in root.rglob("*.png")
                   if p.parent.name in ("image_0", "image_2", "data") and
                   "image_03" not in p.parts)
    dh, dw = declared_hw or hw
    mask = np.zeros(hw, bool)
    mask[10:30, 20:60] = True
    images, anns = [], []
    for i, name in enumerate(files, start=1):
        images.append({"id": i, "file_name": name, "height": dh, "width": dw})
        seg = encode_mask(mask)
        if bad is not None and bad[0] == name:
            seg = bad[1]
        anns.append({"id": i, "image_id": i, "category_id": 3, "score": 0.9, "segmentation": seg})
    path.write_text(json.dumps({"images": images, "annotations": anns}))
    return path
