"""Dropout whose CPU masks come from numpy's PCG64: the transformer's and RotEst's dropout layers.

torch draws a CPU dropout mask with ``bernoulli_`` on one Mersenne-Twister stream (~6 ns per
element on the development machine: 7 % of a ``small``-preset training step at batch 32);
numpy's PCG64 draws 16-bit integers several times faster. Each call seeds a fresh PCG64 from
torch's CPU generator, so a run stays a pure function of ``torch.manual_seed`` and a resumed run
(which restores torch's generator state) draws the same masks. ``p`` is quantised to a multiple
of 1/65536 (0.1 -> 0.100006); the kept values are scaled by the exact inverse of the quantised
keep probability, as inverted dropout does. On other devices, and in eval mode, it is
``torch.nn.functional.dropout``.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

_LEVELS = 1 << 16


class Dropout(nn.Module):
    """Inverted dropout with probability ``p`` in [0, 1): ``(...)`` -> ``(...)``, identity in eval mode."""

    def __init__(self, p: float = 0.5) -> None:
        super().__init__()
        if not 0.0 <= p < 1.0:
            raise ValueError(f"dropout probability must be in [0, 1), got {p}")
        self.p = float(p)
        self.threshold = round(self.p * _LEVELS)  # a draw below it drops the element
        self.scale = _LEVELS / (_LEVELS - self.threshold)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.threshold == 0:
            return x
        if x.device.type != "cpu":
            return nn.functional.dropout(x, self.p, training=True)
        seed = int(torch.randint(0, 2**62, (1,)))  # from torch's generator: reproducible and resumable
        draws = np.random.default_rng(seed).integers(0, _LEVELS, x.numel(), dtype=np.uint16)
        keep = torch.from_numpy(draws >= self.threshold).view(x.shape)
        return x * keep.to(x.dtype).mul_(self.scale)

    def extra_repr(self) -> str:
        return f"p={self.p}"
