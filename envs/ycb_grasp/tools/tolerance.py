"""Grasp-tolerance maps (``ycb-grasp tolerance``): grasp success against one known pose error of the target.

For each object, the target's ground-truth pose is perturbed by the ``offset`` estimator
(:mod:`ycb_grasp.estimators.offset`: translation along the TABLE frame's x, y, z in mm; rotation
about the OBJECT's own x, y, z in degrees) over a grid of magnitudes
(:class:`~ycb_grasp.tools.tolerance_grid.ToleranceGrid`), and the scripted policy grasps from the
perturbed pose. The episodes and their seeds are laid out in :mod:`ycb_grasp.tools.tolerance_grid`:
default base seed 500000, far from the evaluation's seeds 0.., so a map never replays the episodes
it is checked against; the error's sign alternates with the episode, so a curve is a function of
``|error|``. Scenes draw their other objects from all 21 (1-5 objects in total by default), as the
default ``ycb-grasp evaluate`` does, so a map describes the episodes an evaluation runs.

Output in ``out``: one evaluate-style run folder per cell, ``cells/<cell label>/`` (``run.json``,
``episodes.jsonl`` with the fields of :mod:`ycb_grasp.tools.episodes` plus ``axis``, ``magnitude``
(mm or deg, unsigned), ``sign`` and ``error`` (the signed error applied, m or deg)), appended as
episodes finish; ``resume`` runs only the (object, seed) pairs a cell does not hold yet, and the
grid may grow on resume (objects, axes, magnitudes, episodes). Then the map
(:mod:`ycb_grasp.tools.tolerance_report`): ``tolerance.json``, ``tolerance.md``, ``tolerance.png`` (every
tolerance) and ``curves/<object>.png``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from tqdm import tqdm

from ycb_grasp.sim.objects import find_model_files, models_root
from ycb_grasp.sim.objects import spec as object_spec
from ycb_grasp.tools.backends import check_backend, map_workers
from ycb_grasp.tools.episodes import Episode, EpisodeConfig, EstimatorSpec, PolicySpec, worker_runner
from ycb_grasp.tools.records import RECORDS, prepare_run
from ycb_grasp.tools.tolerance_grid import BASELINE, CELLS_DIR, Cell, ToleranceGrid
from ycb_grasp.tools.tolerance_report import write_map


class ToleranceWorker:
    """An :class:`~ycb_grasp.tools.episodes.EpisodeRunner` on the ``offset`` estimator whose error is set per episode."""

    def __init__(self, config: EpisodeConfig, threads: int | None = None) -> None:
        self.runner = worker_runner(config, EstimatorSpec("offset"), PolicySpec(), threads=threads)
        self.estimator = self.runner.env.unwrapped.estimator

    def run(self, cell: Cell, episode: Episode, sign: int) -> dict[str, Any]:
        """The record of one episode with the cell's error of ``sign``."""
        error = cell.offset(sign)
        self.estimator.set_error("x" if cell == BASELINE else cell.axis, error)
        rec = self.runner.run(episode)
        rec.update(estimator=f"offset_{cell.label}", axis=cell.axis, magnitude=cell.magnitude, sign=sign, error=error)
        return rec

    def close(self) -> None:
        self.runner.close()


def tolerance_worker(config: EpisodeConfig, threads: int | None = None) -> ToleranceWorker:
    """The factory :func:`ycb_grasp.tools.backends.map_workers` builds each worker with."""
    return ToleranceWorker(config, threads)


def cell_run_info(config: EpisodeConfig, cell: Cell, seed: int) -> dict[str, Any]:
    """A cell's ``run.json``: what fixes its episodes (a resume with other settings is refused)."""
    return {"label": cell.label, "estimator": {"name": "offset", "axis": cell.axis, "magnitude": cell.magnitude,
                                               "unit": cell.unit, "sign": "+ for even j, - for odd j"},
            "episode_config": config.to_dict(), "seed": seed, "seed_layout": "seed + 21 j + (obj_id - 1)"}


def map_config(control_mode: str = "ee_delta", num_objects: tuple[int, int] | None = None,
               camera_size: tuple[int, int] | None = None, render_settings: str = "fast",
               scenario: str = "pick") -> EpisodeConfig:
    """The episode configuration of a map: scenes of ``scenario`` drawn from all 21 objects, targets set per episode."""
    kwargs: dict[str, Any] = {"control_mode": control_mode, "num_objects": num_objects, "render_settings": render_settings,
                              "scenario": scenario}
    if camera_size is not None:
        kwargs["camera_size"] = tuple(camera_size)
    return EpisodeConfig(objects=(), **kwargs)


def run_map(config: EpisodeConfig, grid: ToleranceGrid, out: str | os.PathLike, workers: int = 1,
            resume: bool = False, progress: bool = True, backend: str = "local",
            ray_address: str | None = None) -> dict[str, Any]:
    """Run (or, with ``resume``, continue) the map's episodes and write the map; returns ``tolerance.json``'s dict.

    Raises:
        ValueError: a bad backend or worker count, or ``out`` already holding records without ``resume``
            (or records of other settings).
    """
    check_backend(backend, workers, ray_address)
    root = models_root()  # the missing-models error here, before any worker starts
    for name in config.objects:
        find_model_files(root, object_spec(name))
    out = Path(out)
    done: dict[Cell, set[tuple[str, int]]] = {}
    for cell in grid.cells():
        run_dir = out / CELLS_DIR / cell.label
        done[cell] = {(r["object"], r["seed"]) for r in prepare_run(run_dir, cell_run_info(config, cell, grid.seed),
                                                                       resume)}
    plan = grid.plan()
    todo = [(c, e, s) for c, e, s in plan if (e.target, e.seed) not in done[c]]
    files = {c: (out / CELLS_DIR / c.label / RECORDS).open("a") for c in grid.cells()}
    try:
        with tqdm(total=len(plan), initial=len(plan) - len(todo), desc="tolerance map", unit="episode",
                  disable=not progress) as bar:
            for rec in map_workers(tolerance_worker, (config,), "run", todo, backend=backend, workers=workers,
                                   address=ray_address):
                f = files[Cell(rec["axis"], rec["magnitude"])]
                f.write(json.dumps(rec) + "\n")
                f.flush()
                bar.update()
                bar.set_postfix(object=rec["object"], cell=f"{rec['axis']} {rec['magnitude']:g}")
    finally:
        for f in files.values():
            f.close()
    return write_map(out, grid, config)
