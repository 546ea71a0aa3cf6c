"""Fit a recipe's phases to a time budget.

After rendering and the probe (a few timed iterations and one timed dev evaluation), the rest of
the budget, less ``reserve_minutes`` for calibration, conversion and the test evaluation and less
the dev evaluations of the curve and of a fine-tune's weight interpolation, is spent training at the
probe's rate. A phase that trains only
part of the network (``train_only``) steps faster: the probe times it too, and the plan gives each
phase its ``speed`` (its rate over the whole network's), so the phases' iteration shares fill the
time. At each later phase's start the phases not yet begun are sized again from the time left and
the rate the training steps so far reached, in whole-network images/s (the probe's few iterations
misjudge it: warm-up, other load). Each plan is written to the recipe folder when made, so a
resumed recipe trains the schedule it started.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

from yolopose.recipe.config import RecipeConfig


@dataclass(frozen=True)
class Plan:
    """Iterations of every phase and the global iterations after which the dev curve gets a point.

    Attributes:
        phase_iters: iterations per phase, in the recipe's order (each >= 1).
        curve_at: global iteration counts (1..total) after which a dev evaluation runs.
        images_per_s: the whole network's training rate the plan assumes; eval_s: seconds per dev
            evaluation.
        train_s: seconds of training planned.
        speeds: each phase's training rate over ``images_per_s`` (1 for a phase that trains it all).
    """

    phase_iters: tuple[int, ...]
    curve_at: tuple[int, ...]
    images_per_s: float
    eval_s: float
    train_s: float
    speeds: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if not self.speeds:  # plans recorded before phase speeds: every phase at the whole network's rate
            object.__setattr__(self, "speeds", (1.0,) * len(self.phase_iters))
        if len(self.speeds) != len(self.phase_iters) or min(self.speeds) <= 0:
            raise ValueError(f"a plan needs one speed > 0 per phase, got {self.speeds} for {len(self.phase_iters)} phases")

    @property
    def total_iters(self) -> int:
        return sum(self.phase_iters)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "Plan":
        return cls(tuple(data["phase_iters"]), tuple(data["curve_at"]), data["images_per_s"], data["eval_s"],
                   data["train_s"], tuple(data.get("speeds", ())))

    def whole_network_rate(self, phases: int, seconds: float, batch: int) -> float:
        """The whole network's images/s implied by the first ``phases`` phases having taken ``seconds``
        (each phase's images weighed by its speed: what a re-plan measures)."""
        return train_seconds(self.phase_iters[:phases], self.speeds[:phases], 1.0, batch) / seconds


def train_seconds(iters: Sequence[float], speeds: Sequence[float], images_per_s: float, batch: int) -> float:
    """Seconds to train ``iters[i]`` iterations of each phase at ``images_per_s * speeds[i]``."""
    return sum(n * batch / (images_per_s * v) for n, v in zip(iters, speeds))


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
              previous: Plan | None = None, from_phase: int = 0, speeds: tuple[float, ...] | None = None) -> Plan:
    """The plan for the time left: ``budget_s - elapsed_s - reserve``, less the curve's evaluations.

    ``images_per_s`` is the whole network's training rate and ``speeds`` each phase's rate over it
    (default: ``previous``'s, else 1 for every phase); the phases' iterations keep the shares of
    their ``fraction`` and together fill the time. With ``previous`` and ``from_phase`` k, phases
    before k keep ``previous``'s iterations and curve points, and phases k.. share the time left: a
    re-plan at a phase boundary. The first plan raises a ValueError when rendering and the probe
    have used the budget; a re-plan then gives each remaining phase one iteration (the recipe ends
    late rather than without its phases).
    """
    if images_per_s <= 0:
        raise ValueError(f"the measured training rate is {images_per_s} images/s; cannot plan a schedule")
    if speeds is None:
        speeds = previous.speeds if previous is not None else (1.0,) * len(recipe.phases)
    if len(speeds) != len(recipe.phases):
        raise ValueError(f"{len(speeds)} phase speeds for the {len(recipe.phases)} phases of recipe {recipe.name}")
    kept = previous.phase_iters[:from_phase] if previous is not None else ()
    offset = sum(kept)
    kept_points = tuple(c for c in previous.curve_at if c <= offset) if previous is not None else ()
    phases, rest_speeds = recipe.phases[from_phase:], tuple(speeds[from_phase:])
    points = max(1, recipe.curve_points - len(kept_points))
    left = budget_s - elapsed_s - recipe.reserve_minutes * 60 - points * eval_s - recipe.interpolation_s(eval_s)
    fractions = [p.fraction / sum(q.fraction for q in phases) for p in phases]
    seconds_per_iter = train_seconds(fractions, rest_speeds, images_per_s, recipe.batch)  # of the phases' mix
    iters = math.floor(left / seconds_per_iter) if left > 0 else 0
    if recipe.max_iters is not None:
        iters = min(iters, recipe.max_iters - offset)
    if iters < len(phases):
        if previous is None:
            raise ValueError(f"the budget leaves {max(left, 0) / 60:.1f} min for training after {elapsed_s / 60:.1f} "
                             f"min of rendering and probing: too little for {len(phases)} phases at "
                             f"{images_per_s:.1f} images/s; give more --minutes or a recipe with fewer images")
        iters = len(phases)
    new = split_iterations(iters, fractions)
    total = sum(new)
    points = min(points, total)
    curve_new = tuple(sorted({offset + max(1, round(total * (k + 1) / points)) for k in range(points)}))
    train_s = train_seconds(new, rest_speeds, images_per_s, recipe.batch)
    return Plan(tuple(kept) + new, kept_points + curve_new, images_per_s, eval_s, train_s, tuple(speeds))
