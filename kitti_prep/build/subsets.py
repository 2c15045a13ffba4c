"""Train/val assignment: by sequence group (drive or sequence), never by frame."""

from __future__ import annotations

import hashlib


def assign_subset(group: str, val_fraction: float, seed: int) -> str:
    """``"train"`` or ``"val"`` for a sequence group, by a stable hash (never by frame).

    Args:
        group: the group (``SequenceSpec.group``).
        val_fraction: the share of groups in ``val``; >= 1 puts all there, <= 0 none.
        seed: changes the hash, so another seed draws another split.
    """
    if val_fraction >= 1.0:
        return "val"
    if val_fraction <= 0.0:
        return "train"
    digest = hashlib.sha256(f"{seed}:{group}".encode()).digest()
    return "val" if int.from_bytes(digest[:8], "big") / 2**64 < val_fraction else "train"
