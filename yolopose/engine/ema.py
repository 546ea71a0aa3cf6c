"""Exponential moving average of the training weights (``yolopose train --ema DECAY``).

The average is ``torch.optim.swa_utils.AveragedModel`` with an EMA update whose decay ramps up
as in TensorFlow's ``ExponentialMovingAverage(num_updates=...)``::

    decay_n = min(DECAY, (1 + n) / (10 + n))      n = updates so far

so the first steps, whose weights are far from where training goes, leave the average quickly
(a run of a few hundred iterations at DECAY 0.999 would otherwise stay near its initial weights).
Only parameters are averaged; buffers (frozen BatchNorm statistics) follow the training model.
A run with ``--ema`` writes the averaged weights as each checkpoint's model (what ``eval``,
``calibrate`` and the release file read) and keeps the training weights in ``train_state.pt``
for an exact resume.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.optim.swa_utils import AveragedModel


def ema_decay_at(decay: float, updates: int) -> float:
    """The decay of update number ``updates`` (0-based count of earlier updates)."""
    return min(decay, (1.0 + updates) / (10.0 + updates))


def build_ema(model: nn.Module, decay: float) -> AveragedModel:
    """An :class:`AveragedModel` of ``model`` whose :meth:`update_parameters` applies the ramped EMA."""
    if not 0.0 < decay < 1.0:
        raise ValueError(f"--ema decay must be in (0, 1) (e.g. 0.999), got {decay}")

    @torch.no_grad()
    def update(averaged: list[torch.Tensor], current: list[torch.Tensor], n_averaged: torch.Tensor) -> None:
        # AveragedModel copies the weights on the first update and calls this from the second on,
        # with n_averaged = updates so far (>= 1); parameters are floating point
        torch._foreach_lerp_(averaged, current, 1.0 - ema_decay_at(decay, int(n_averaged)))

    return AveragedModel(model, multi_avg_fn=update, use_buffers=False)
