"""Training curves: ``RUN/log.csv`` -> ``RUN/curves.png``.

``log.csv`` has a header row naming its columns; ``step`` is the optimiser step, ``lr_*`` are
learning rates, ``instances`` counts objects per batch, every other column is a loss term (e.g.
``total, L_p, L_p_static, L_p_dynamic, L_lrp, L_disp, L_lr, L_hint, L_gc``). Cells are empty
where a stage did not compute a term. Columns are read by name, so columns appended later are
plotted too.
"""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path

import numpy as np

from kitti_prep.errors import CorruptFileError, DataLayoutError

NOT_LOSSES = ("step", "instances")
"""Columns that are not loss terms (besides ``lr_*``)."""


def read_log(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read a training ``log.csv`` into float columns.

    Returns:
        Column name -> values, shape (rows,), float64, NaN where a cell is empty.

    Raises:
        DataLayoutError: the file does not exist.
        CorruptFileError: no ``step`` column, no rows, or a cell that is not a number.
    """
    path = Path(path)
    if not path.is_file():
        raise DataLayoutError(f"training log {path} does not exist (kitti-prep train writes it "
                              "into the run folder)")
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    if not rows or "step" not in [c.strip() for c in rows[0]]:
        raise CorruptFileError(f"training log {path} has no header row with a 'step' column")
    header = [c.strip() for c in rows[0]]
    body = [r for r in rows[1:] if any(c.strip() for c in r)]
    if not body:
        raise CorruptFileError(f"training log {path} has a header but no rows yet")
    columns = {name: np.full(len(body), np.nan) for name in header}
    for i, row in enumerate(body, start=2):
        for name, cell in zip(header, row):
            cell = cell.strip()
            if cell:
                try:
                    columns[name][i - 2] = float(cell)
                except ValueError:
                    raise CorruptFileError(f"training log {path} line {i}: {name} = {cell!r} is "
                                           "not a number") from None
    return columns


def smooth(values: np.ndarray, span: int) -> np.ndarray:
    """Exponential moving average over the finite values (NaN stays NaN), as TensorBoard does.

    Args:
        values: shape (N,), float.
        span: the EMA's span in samples, ``alpha = 2 / (span + 1)``.
    """
    alpha = 2.0 / (max(span, 1) + 1.0)
    out = np.full_like(values, np.nan, dtype=np.float64)
    acc = None
    for i, v in enumerate(values):
        if math.isfinite(v):
            acc = v if acc is None else (1 - alpha) * acc + alpha * v
            out[i] = acc
    return out


def write_curves(run_dir: str | os.PathLike) -> Path:
    """Draw every loss column of ``RUN/log.csv`` (raw and smoothed) into ``RUN/curves.png``.

    Top: the loss terms against the step, each raw (faint) and smoothed (EMA over ~5 % of the
    rows), on a log scale when all are positive and span more than a factor 10. Bottom: the
    learning rates (log scale) and, on the right axis, the instances per batch, where logged.

    Args:
        run_dir: the run folder holding ``log.csv``.

    Returns:
        The path of ``curves.png`` (written atomically).

    Raises:
        DataLayoutError, CorruptFileError: see :func:`read_log`.
        PlotDependencyError: matplotlib is missing.
    """
    from kitti_prep.plots.figure import pyplot, save_png

    run_dir = Path(run_dir)
    cols = read_log(run_dir / "log.csv")
    plt = pyplot()
    step = cols["step"]
    losses = [n for n in cols if n not in NOT_LOSSES and not n.startswith("lr_")
              and np.isfinite(cols[n]).any()]
    lrs = [n for n in cols if n.startswith("lr_") and np.isfinite(cols[n]).any()]
    has_inst = "instances" in cols and np.isfinite(cols["instances"]).any()
    span = max(3, len(step) // 20)

    fig, (ax, ax_lr) = plt.subplots(2, 1, figsize=(10, 7), sharex=True,
                                    gridspec_kw={"height_ratios": [3, 1]}, constrained_layout=True)
    for k, name in enumerate(losses):
        colour = f"C{k % 10}"
        v = cols[name]
        keep = np.isfinite(v)
        width = 2.2 if name == "total" else 1.4
        ax.plot(step[keep], v[keep], color=colour, alpha=0.25, linewidth=0.8)
        ax.plot(step[keep], smooth(v, span)[keep], color=colour, linewidth=width, label=name)
    finite = np.concatenate([cols[n][np.isfinite(cols[n])] for n in losses]) if losses else np.array([])
    if finite.size and finite.min() > 0 and finite.max() / finite.min() > 10:
        ax.set_yscale("log")
    ax.set_ylabel("loss")
    ax.set_title(f"training curves: {run_dir.name} ({len(step)} rows, last step {int(np.nanmax(step))})")
    ax.grid(True, which="both", alpha=0.3)
    if losses:
        ax.legend(loc="upper right", ncol=min(4, len(losses)), fontsize=9)
    else:
        ax.text(0.5, 0.5, "no loss values logged yet", ha="center", va="center", transform=ax.transAxes)

    for k, name in enumerate(lrs):
        v = cols[name]
        keep = np.isfinite(v)
        ax_lr.plot(step[keep], v[keep], color=f"C{k % 10}", linestyle=("-", "--", ":")[k % 3],
                   linewidth=1.6, drawstyle="steps-post", label=name)
    if lrs:
        ax_lr.set_yscale("log")
        ax_lr.set_ylabel("learning rate")
    if has_inst:
        ax_in = ax_lr.twinx()
        v = cols["instances"]
        keep = np.isfinite(v)
        ax_in.plot(step[keep], smooth(v, span)[keep], color="0.35", linewidth=1.0, label="instances")
        ax_in.set_ylabel("instances / batch")
    handles = ax_lr.get_legend_handles_labels()[0] + (ax_in.get_legend_handles_labels()[0] if has_inst else [])
    if handles:
        ax_lr.legend(handles=handles, loc="best", fontsize=8, framealpha=0.9)
    ax_lr.set_xlabel("step")
    ax_lr.grid(True, alpha=0.3)
    return save_png(fig, run_dir / "curves.png")
