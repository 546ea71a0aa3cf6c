"""Fit a recipe's phases to a time budget.

After rendering and the probe (a few timed iterations and one timed dev evaluation), the rest of
the budget, less ``reserve_minutes`` for calibration, conversion and the test evaluation and less
the dev evaluations of the curve, is spent training at the probe's rate. The plan is written to
the recipe folder once, so a resumed recipe trains the schedule it started.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from yolopose.recipe.config import RecipeConfig


@dataclass(frozen=True)
class Plan:
    """Iterations of every phase and the global iterations after which the dev curve gets a point.

    Attributes:
        phase_iters: iterations per phase, in the recipe's order (each >= 1).
        curve_at: global iteration counts (1..total) after which a dev evaluation runs.
        images_per_s: the probe's training rate; eval_s: its seconds per dev evaluation.
        train_s: seconds of training planned.
    """

    phase_iters: tuple[int, ...]
    curve_at: tuple[int, ...]
    images_per_s: float
    eval_s: float
    train_s: float

    @property
    def total_iters(self) -> int:
        return sum(self.phase_iters)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "Plan":
        return cls(tuple(data["phase_iters"]), tuple(data["curve_at"]), data["images_per_s"], data["eval_s"],
                   data["train_s"])


def split_iterations(total: int, fractions: list[float]) -> tuple[int, ...]:
    """``total`` iterations shared by ``fractions`` (largest remainder, each phase >= 1)."""
    total = max(total, len(fractions))
    raw = [f * total for f in fractions]
    parts = [max(1, math.floor(r)) for r in raw]
    order = sorted(range(len(raw)), key=lambda i: raw[i] - math.floor(raw[i]), reverse=True)
    i = 0
    while sum(parts) < total:
        parts[order[i % len(order)]] += 1
        i += 1
    while sum(parts) > total:  # only when the >= 1 floor pushed it over
        j = max(range(len(parts)), key=lambda k: parts[k])
        parts[j] -= 1
    return tuple(parts)


def make_plan(recipe: RecipeConfig, budget_s: float, elapsed_s: float, images_per_s: float, eval_s: float) -> Plan:
    """The plan for the time left: ``budget_s - elapsed_s - reserve``, less the curve's evaluations.

    Raises a ValueError when rendering and the probe have already used the budget.
    """
    if images_per_s <= 0:
        raise ValueError(f"the probe measured {images_per_s} images/s; cannot plan a schedule")
    left = budget_s - elapsed_s - recipe.reserve_minutes * 60 - recipe.curve_points * eval_s
    iters = math.floor(left * images_per_s / recipe.batch) if left > 0 else 0
    if recipe.max_iters is not None:
        iters = min(iters, recipe.max_iters)
    if iters < len(recipe.phases):
        raise ValueError(f"the budget leaves {max(left, 0) / 60:.1f} min for training after {elapsed_s / 60:.1f} min "
                         f"of rendering and probing: too little for {len(recipe.phases)} phases at "
                         f"{images_per_s:.1f} images/s; give more --minutes or a recipe with fewer images")
    phase_iters = split_iterations(iters, [p.fraction for p in recipe.phases])
    total = sum(phase_iters)
    points = min(recipe.curve_points, total)
    curve_at = tuple(sorted({max(1, round(total * (k + 1) / points)) for k in range(points)}))
    return Plan(phase_iters, curve_at, images_per_s, eval_s, total * recipe.batch / images_per_s)
