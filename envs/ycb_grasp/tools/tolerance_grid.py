"""The grid of a tolerance map (:mod:`ycb_grasp.tools.tolerance`): its cells, its episodes and their seeds,
and the cells' records on disk.

A cell is (axis, magnitude): translation along the TABLE frame's x, y, z (mm) or rotation about the
OBJECT's own x, y, z (degrees), as the ``offset`` estimator applies it
(:mod:`ycb_grasp.estimators.offset`); the unperturbed cell (``axis="none"``, magnitude 0: the oracle)
is shared by all axes. Episode ``j`` of the object with obj_id ``k`` uses env seed
``seed + 21 j + (k - 1)`` (:func:`episode_seed`) and the error's sign ``+`` for even ``j``, ``-`` for
odd ``j`` (:func:`episode_sign`), the same plan for every cell of the object.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from ycb_grasp.estimators.offset import AXES, ROTATION_AXES, TRANSLATION_AXES, error_label
from ycb_grasp.sim.objects import resolve_names
from ycb_grasp.sim.objects import spec as object_spec
from ycb_grasp.tools.episodes import Episode
from ycb_grasp.tools.records import RECORDS, load_records

NUM_CATALOGUE = 21  # obj_ids 1..21: the seed layout of one round of episodes
DEFAULT_SEED = 500_000
DEFAULT_MAGNITUDES_MM = (5.0, 10.0, 15.0, 20.0, 40.0)
DEFAULT_MAGNITUDES_DEG = (10.0, 20.0, 40.0)
DEFAULT_EPISODES_PER_CELL = 8
DEFAULT_BASELINE_EPISODES = 16
BASELINE_AXIS = "none"
CELLS_DIR = "cells"


@dataclass(frozen=True, order=True)
class Cell:
    """One grid cell: ``axis`` (one of :data:`ycb_grasp.estimators.offset.AXES`, or ``"none"``) and the
    unsigned ``magnitude`` (mm for x, y, z; degrees for rx, ry, rz; 0 for ``"none"``)."""

    axis: str
    magnitude: float

    def __post_init__(self) -> None:
        if self.axis == BASELINE_AXIS:
            if self.magnitude != 0:
                raise ValueError(f"the unperturbed cell has magnitude 0, got {self.magnitude}")
        elif self.axis not in AXES:
            raise ValueError(f"axis must be one of {list(AXES)}, got {self.axis!r}")
        elif not self.magnitude > 0:
            raise ValueError(f"a perturbed cell's magnitude must be > 0 (mm or deg), got {self.magnitude}")
        object.__setattr__(self, "magnitude", float(self.magnitude))

    @property
    def unit(self) -> str:
        return "deg" if self.axis in ROTATION_AXES else "mm"

    def offset(self, sign: int) -> float:
        """The ``offset`` estimator's signed magnitude: metres for a translation, degrees for a rotation."""
        if self.axis == BASELINE_AXIS:
            return 0.0
        return sign * (self.magnitude / 1000.0 if self.axis in TRANSLATION_AXES else self.magnitude)

    @property
    def label(self) -> str:
        """``unperturbed``, ``x_10mm``, ``rz_20deg``: its folder under ``cells/``."""
        return "unperturbed" if self.axis == BASELINE_AXIS else error_label(self.axis, self.offset(+1))


BASELINE = Cell(BASELINE_AXIS, 0.0)


def episode_seed(seed: int, obj_id: int, j: int) -> int:
    """Env seed of episode ``j`` of the object ``obj_id`` (module docstring)."""
    return seed + NUM_CATALOGUE * j + (obj_id - 1)


def episode_sign(j: int) -> int:
    """+1 for even ``j``, -1 for odd ``j``."""
    return 1 if j % 2 == 0 else -1


@dataclass(frozen=True)
class ToleranceGrid:
    """What a map measures.

    Attributes:
        objects: the mapped objects (names; default all 21).
        axes: error axes, a subset of ``x y z rx ry rz``.
        magnitudes_mm: translation magnitudes, mm (> 0).
        magnitudes_deg: rotation magnitudes, degrees (> 0).
        episodes_per_cell: episodes of each perturbed cell (per object).
        baseline_episodes: episodes of the unperturbed cell (per object).
        seed: base seed (:func:`episode_seed`).
    """

    objects: tuple[str, ...] = ()
    axes: tuple[str, ...] = AXES
    magnitudes_mm: tuple[float, ...] = DEFAULT_MAGNITUDES_MM
    magnitudes_deg: tuple[float, ...] = DEFAULT_MAGNITUDES_DEG
    episodes_per_cell: int = DEFAULT_EPISODES_PER_CELL
    baseline_episodes: int = DEFAULT_BASELINE_EPISODES
    seed: int = DEFAULT_SEED

    def __post_init__(self) -> None:
        object.__setattr__(self, "objects", tuple(resolve_names(list(self.objects) or None)))
        bad = [a for a in self.axes if a not in AXES]
        if bad or not self.axes or len(set(self.axes)) != len(self.axes):
            raise ValueError(f"axes must be distinct names of {list(AXES)}, got {list(self.axes)}")
        object.__setattr__(self, "axes", tuple(a for a in AXES if a in self.axes))
        for name, unit in (("magnitudes_mm", "mm"), ("magnitudes_deg", "deg")):
            values = tuple(float(v) for v in getattr(self, name))
            if any(not v > 0 for v in values) or len(set(values)) != len(values):
                raise ValueError(f"{name} must be distinct magnitudes > 0 ({unit}), got {list(values)}")
            object.__setattr__(self, name, tuple(sorted(values)))
        if any(a in TRANSLATION_AXES for a in self.axes) and not self.magnitudes_mm:
            raise ValueError("translation axes need at least one magnitude in mm")
        if any(a in ROTATION_AXES for a in self.axes) and not self.magnitudes_deg:
            raise ValueError("rotation axes need at least one magnitude in degrees")
        if max(self.magnitudes_mm, default=0) > 500 or max(self.magnitudes_deg, default=0) > 180:
            raise ValueError("magnitudes are at most 500 mm and 180 deg")
        for name in ("episodes_per_cell", "baseline_episodes"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")

    def magnitudes(self, axis: str) -> tuple[float, ...]:
        return self.magnitudes_deg if axis in ROTATION_AXES else self.magnitudes_mm

    def cells(self) -> list[Cell]:
        """The unperturbed cell, then every (axis, magnitude) in axis order."""
        return [BASELINE] + [Cell(a, m) for a in self.axes for m in self.magnitudes(a)]

    def episodes(self, cell: Cell) -> int:
        return self.baseline_episodes if cell == BASELINE else self.episodes_per_cell

    def plan(self) -> list[tuple[Cell, Episode, int]]:
        """(cell, episode, sign) of every episode, object by object (a cut-short run has whole objects first)."""
        out = []
        for name in self.objects:
            obj_id = object_spec(name).obj_id
            for cell in self.cells():
                for j in range(self.episodes(cell)):
                    out.append((cell, Episode(j, episode_seed(self.seed, obj_id, j), name), episode_sign(j)))
        return out

    def to_dict(self) -> dict[str, Any]:
        return json.loads(json.dumps(asdict(self)))


def load_cells(out: str | os.PathLike) -> dict[Cell, list[dict[str, Any]]]:
    """Every cell folder under ``out/cells`` and its records (a cut-off last line is ignored)."""
    cells: dict[Cell, list[dict[str, Any]]] = {}
    root = Path(out) / CELLS_DIR
    for run_file in sorted(root.glob("*/run.json")):
        est = json.loads(run_file.read_text())["estimator"]
        try:
            records = load_records(run_file.parent / RECORDS)
        except ValueError:  # an interrupted run's half-written last line: readable after a --resume repairs it
            lines = (run_file.parent / RECORDS).read_text().splitlines()
            records = [json.loads(ln) for ln in lines[:-1]]
        cells[Cell(est["axis"], est["magnitude"])] = records
    return cells
