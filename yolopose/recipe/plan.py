"""Fit a recipe's phases to a time budget.

After rendering and the probe (a few timed iterations and one timed dev evaluation), the rest of
the budget, less ``reserve_minutes`` for calibration, conversion and the test evaluation and less
the dev evaluations of the curve, is spent training at the probe's rate. At each later phase's
start the phases not yet begun are sized again from the time left and the rate the training steps
so far reached (the probe's few iterations misjudge it: warm-up, other load). Each plan is written
to the recipe folder when made, so a resumed recipe trains the schedule it started.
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


def make_plan(recipe: RecipeConfig, budget_s: float, elapsed_s: float, images_per_s: float, eval_s: float,
              previous: Plan | None = None, from_phase: int = 0) -> Plan:
    """The plan for the time left: ``budget_s - elapsed_s - reserve``, less the curve's evaluations.

    With ``previous`` and ``from_phase`` k, phases before k keep ``previous``'s iterations and curve
    points, and phases k.. share the time left at ``images_per_s`` (the rate measured so far): a
    re-plan at a phase boundary. The first plan raises a ValueError when rendering and the probe
    have used the budget; a re-plan then gives each remaining phase one iteration (the recipe ends
    late rather than without its phases).
    """
    if images_per_s <= 0:
        raise ValueError(f"the measured training rate is {images_per_s} images/s; cannot plan a schedule")
    kept = previous.phase_iters[:from_phase] if previous is not None else ()
    offset = sum(kept)
    kept_points = tuple(c for c in previous.curve_at if c <= offset) if previous is not None else ()
    phases = recipe.phases[from_phase:]
    points = max(1, recipe.curve_points - len(kept_points))
    left = budget_s - elapsed_s - recipe.reserve_minutes * 60 - points * eval_s
    iters = math.floor(left * images_per_s / recipe.batch) if left > 0 else 0
    if recipe.max_iters is not None:
        iters = min(iters, recipe.max_iters - offset)
    if iters < len(phases):
        if previous is None:
            raise ValueError(f"the budget leaves {max(left, 0) / 60:.1f} min for training after {elapsed_s / 60:.1f} "
                             f"min of rendering and probing: too little for {len(phases)} phases at "
                             f"{images_per_s:.1f} images/s; give more --minutes or a recipe with fewer images")
        iters = len(phases)
    fractions = [p.fraction for p in phases]
    new = split_iterations(iters, [f / sum(fractions) for f in fractions])
    total = sum(new)
    points = min(points, total)
    curve_new = tuple(sorted({offset + max(1, round(total * (k + 1) / points)) for k in range(points)}))
    return Plan(tuple(kept) + new, kept_points + curve_new, images_per_s, eval_s, total * recipe.batch / images_per_s)
