"""The clear-the-table task of ``YCBClear-v0``: pick every object of a fixed scene and place it in a zone.

Protocol (after SceneReplica, arXiv 2306.15620): a scene of :mod:`ycb_grasp.tasks.clear_scenes`
is loaded; each *attempt* targets one object still on the table (by the ``ordering``), grasps it
(the pick task's rule: lifted >= 0.10 m and held for 1 s) and places it in the place zone; the
estimator then runs again on the new camera image. An object gets ``1 + retries`` attempts; the
episode ends when every object is placed or has used its attempts.

Orderings (:data:`ycb_grasp.choices.CLEAR_ORDERINGS`): ``nearest_first`` (the object on the table
nearest to the gripper's home, in the table plane: SceneReplica's near-to-far), ``random`` (a
fixed permutation of the scene drawn from the episode seed), ``policy`` (the action chooses).

*Deferred* (:meth:`ClearTask.defer`, a policy's choice, e.g. when no view gave a confident
estimate): the object goes behind every object not deferred, without spending an attempt; each
object can be deferred once.

*Placed*: after release, the object's centre rests over :data:`PLACE_ZONE`. *Off the table*: an
object whose centre fell below the table top; it leaves the task (recorded). Objects a pick
moved by more than :data:`MOVED` m are recorded as ``moved`` in that attempt's entry.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ycb_grasp.choices import CLEAR_ORDERINGS
from ycb_grasp.sim.scene import Workspace
from ycb_grasp.sim.world import World

MOVED = 0.02  # m


@dataclass(frozen=True)
class PlaceZone:
    """A rectangle of the table (table frame, metres) beside the spawn area, at the edge of the
    camera's view (the workspace's ``place_zone``, drawn on the table as a blue mark), with
    ``slots`` drop points along x at y = 0.35 (the gripper reaches y <= 0.36)."""

    x: tuple[float, float] = Workspace.place_zone[0]
    y: tuple[float, float] = Workspace.place_zone[1]
    slots: int = 5

    def drop_point(self, k: int) -> tuple[float, float]:
        """(x, y) of the ``k``-th release (cycling through the slots)."""
        xs = np.linspace(self.x[0] + 0.06, self.x[1] - 0.06, self.slots)
        return float(xs[k % self.slots]), float(np.clip(0.35, *self.y))

    def contains(self, xy: np.ndarray) -> bool:
        return bool(self.x[0] <= xy[0] <= self.x[1] and self.y[0] <= xy[1] <= self.y[1])


PLACE_ZONE = PlaceZone()


@dataclass
class ClearState:
    """The progress of one clear episode (object indices into the world's ``object_models``)."""

    scene: int
    ordering: str
    objects: list[int]
    order: list[int]  # the random ordering's permutation (the scene's objects)
    on_table: list[int] = field(default_factory=list)
    placed: list[int] = field(default_factory=list)
    off_table: list[int] = field(default_factory=list)
    attempts: dict[int, int] = field(default_factory=dict)
    picks: list[dict[str, Any]] = field(default_factory=list)
    deferred: list[int] = field(default_factory=list)  # deferred once, in the order they were


class ClearTask:
    """The clear-the-table rules on a :class:`World` (see the module docstring)."""

    def __init__(self, world: World, ordering: str = "nearest_first", retries: int = 0,
                 zone: PlaceZone = PLACE_ZONE) -> None:
        if ordering not in CLEAR_ORDERINGS:
            raise ValueError(f"ordering={ordering!r} is not supported; use one of {list(CLEAR_ORDERINGS)}")
        if not (isinstance(retries, (int, np.integer)) and retries >= 0):
            raise ValueError(f"retries must be an int >= 0 (extra attempts per object), got {retries!r}")
        self.world, self.ordering, self.retries, self.zone = world, ordering, int(retries), zone
        self.state: ClearState | None = None

    def reset(self, scene: int, objects: list[int], rng: np.random.Generator) -> None:
        """Start clearing ``objects`` (loaded in the world) of scene number ``scene``."""
        order = [int(i) for i in rng.permutation(sorted(objects))]
        self.state = ClearState(scene, self.ordering, sorted(objects), order, on_table=sorted(objects),
                                attempts={i: 0 for i in objects})

    # ------------------------------------------------------------------ choosing
    def candidates(self) -> list[int]:
        """Objects on the table with attempts left."""
        s = self.state
        return [i for i in s.on_table if s.attempts[i] <= self.retries]

    def next_target(self) -> int | None:
        """The ordering's next object (None when done; for ``policy`` the nearest, a default only); deferred
        objects come after every other candidate."""
        cands = self.candidates()
        if not cands:
            return None
        cands = [i for i in cands if i not in self.state.deferred] or cands
        if self.ordering == "random":
            return next(i for i in self.state.order if i in cands)
        home = np.array(self.world.workspace.home[:2])
        return min(cands, key=lambda i: (float(np.linalg.norm(self.world.object_pose_world(i)[:2, 3] - home)), i))

    @property
    def done(self) -> bool:
        return not self.candidates()

    def can_defer(self, i: int) -> bool:
        """Object index ``i`` has not been deferred yet and another candidate could go first."""
        return i not in self.state.deferred and any(c != i for c in self.candidates())

    def defer(self, i: int) -> None:
        """Put object index ``i`` behind the other candidates (no attempt spent); ValueError unless :meth:`can_defer`."""
        if not self.can_defer(i):
            raise ValueError(f"object {self.world.object_models[i].name} cannot be deferred: it was deferred before, "
                             "or no other object is left to go first")
        self.state.deferred.append(int(i))

    # ------------------------------------------------------------------ judging
    def positions(self) -> dict[int, np.ndarray]:
        return {i: self.world.object_pose_world(i)[:3, 3].copy() for i in self.state.objects}

    def settle_outcome(self, target: int, before: dict[int, np.ndarray]) -> dict[str, Any]:
        """After an attempt on ``target``: move it to ``placed`` if it rests in the zone, drop objects
        that fell off the table; returns {"placed", "off_table", "moved"} (object names)."""
        s, w = self.state, self.world
        after = self.positions()
        s.attempts[target] += 1
        placed = target in s.on_table and self.zone.contains(after[target][:2]) and after[target][2] > w.table_height
        if placed:
            s.on_table.remove(target)
            s.placed.append(target)
        fell = [i for i in s.on_table if after[i][2] < w.table_height]
        for i in fell:
            s.on_table.remove(i)
            s.off_table.append(i)
        moved = [i for i in s.on_table if i != target and np.linalg.norm(after[i] - before[i]) > MOVED]
        name = lambda i: w.object_models[i].name  # noqa: E731
        return {"placed": bool(placed), "off_table": [name(i) for i in fell], "moved": [name(i) for i in moved]}

    @property
    def cleared(self) -> float:
        """Fraction of the scene's objects placed."""
        return len(self.state.placed) / len(self.state.objects)
