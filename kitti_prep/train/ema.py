"""An exponential moving average of the networks' weights (Polyak averaging).

With batch-2 training the weights of a single step carry the noise of its two images; the
average over the last steps does not (on the learning benchmark's depth stage,
``tests/bench/bench_learning.py``, the README's "Does it learn?" gives the figures). Every
floating-point entry of a state dict (weights and BatchNorm running statistics) is averaged,
integer entries (``num_batches_tracked``) are copied. The decay of update ``n`` (1 for the
first) is ``min(decay, n / (n + 9))`` (as timm's ``ModelEmaV2`` warms up), so early
checkpoints average over about the last tenth of their steps rather than over the random
initialisation.
"""

from __future__ import annotations

import torch
from torch import nn


def warmed_decay(decay: float, updates: int) -> float:
    """The decay of the ``updates``-th update (1 for the first): ``min(decay, n / (n + 9))``."""
    return min(decay, updates / (updates + 9.0))


class WeightAverage:
    """Running averages of named modules' state dicts.

    Args:
        modules: name -> module, e.g. ``{"depth_net": ..., "objmotion_net": ...}``.
        decay: the average's decay per step, in ``[0, 1)`` (0.999: about the last 1000 steps).
    """

    def __init__(self, modules: dict[str, nn.Module], decay: float):
        if not 0.0 <= decay < 1.0:
            raise ValueError(f"decay must be in [0, 1), got {decay}")
        self.modules = modules
        self.decay = decay
        self.updates = 0
        self.average = {name: {k: v.detach().clone() for k, v in m.state_dict().items()}
                        for name, m in modules.items()}

    @torch.no_grad()
    def update(self) -> None:
        """Fold the modules' current weights into the average (call after each optimiser step)."""
        self.updates += 1
        d = warmed_decay(self.decay, self.updates)
        for name, m in self.modules.items():
            avg = self.average[name]
            for k, v in m.state_dict().items():
                if v.dtype.is_floating_point:
                    avg[k].mul_(d).add_(v.detach(), alpha=1.0 - d)
                else:
                    avg[k].copy_(v)

    def state_dict(self) -> dict:
        """``{"decay", "updates", name: state dict ...}``: what a checkpoint stores."""
        return {"decay": self.decay, "updates": self.updates,
                **{name: dict(avg) for name, avg in self.average.items()}}

    def load_state_dict(self, state: dict) -> None:
        """Restore a :meth:`state_dict` (a resumed run continues the same average)."""
        self.updates = int(state["updates"])
        for name, avg in self.average.items():
            for k, v in state[name].items():
                avg[k].copy_(v)
