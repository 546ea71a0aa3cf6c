"""Closed-loop evaluation (``ycb-grasp evaluate``): episodes planned, run on a backend, recorded, tabulated.

The data flows one way: the command line (:mod:`ycb_grasp.tools.evaluate_cli`) builds an
:class:`~ycb_grasp.tools.episodes.EpisodeConfig` and the estimator and policy specs; :func:`evaluate`
plans the episodes, skips those a run folder already holds (resume), runs the rest on a backend
(:func:`ycb_grasp.tools.backends.map_workers`: this process, spawned processes or Ray actors, each
building its :class:`~ycb_grasp.tools.episodes.EpisodeRunner` once), appends each record as it
arrives (:mod:`ycb_grasp.tools.records`) and writes the run's table (:mod:`ycb_grasp.tools.report`).

Output, per run (``<out>/<label>/`` for the ``pick`` scenario, ``<out>/<scenario>/<label>/`` for the
others; label e.g. ``oracle``, ``noisy_t10mm_r5deg_m0``, ``yolopose``):
``run.json``, ``episodes.jsonl`` (one record per finished episode: fields in
:mod:`ycb_grasp.tools.episodes`), ``table.md`` / ``table.json`` (success per target object) and, with
``videos``, ``videos/episode_NNNN.mp4`` replays (:mod:`ycb_grasp.tools.replay`).
Seeds depend only on the episode, so the records of every backend and worker count are equal.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from tqdm import tqdm

from ycb_grasp.sim.objects import find_model_files, models_root, resolve_names
from ycb_grasp.sim.objects import spec as object_spec
from ycb_grasp.tools.backends import check_backend, map_workers
from ycb_grasp.tools.episodes import Episode, EpisodeConfig, EstimatorSpec, PolicySpec, run_name, worker_runner
from ycb_grasp.tools.records import RECORDS, load_records, prepare_run, record_key
from ycb_grasp.tools.report import write_object_table


def _check_models(config: EpisodeConfig) -> None:
    """Raise the library's missing-models error here, in the parent, before any worker is spawned."""
    root = models_root()
    for name in resolve_names(list(config.objects) or None):
        find_model_files(root, object_spec(name))




def run_episodes(config: EpisodeConfig, spec: EstimatorSpec, episodes: list[Episode], workers: int = 1,
                 backend: str = "local", ray_address: str | None = None,
                 policy: PolicySpec = PolicySpec(), videos: int = 0,
                 run_dir: str | os.PathLike | None = None) -> Iterator[dict[str, Any]]:
    """Records of ``episodes`` in completion order, on ``backend`` with ``workers`` workers
    (:func:`ycb_grasp.tools.backends.map_workers`; ``ray_address`` = a Ray cluster); episodes with
    an index below ``videos`` are replayed to ``<run_dir>/videos/`` (written where they run)."""
    check_backend(backend, workers, ray_address)
    if not episodes:
        return
    if backend == "ray" or min(workers, len(episodes)) > 1:
        _check_models(config)
    init = (config, spec, policy, videos, None if run_dir is None else str(run_dir))
    yield from map_workers(worker_runner, init, "run", [(e,) for e in episodes],
                           backend=backend, workers=workers, address=ray_address)


def evaluate(config: EpisodeConfig, spec: EstimatorSpec, episodes: int, out: str | os.PathLike,
             workers: int = 1, resume: bool = False, progress: bool = True, backend: str = "local",
             ray_address: str | None = None, policy: PolicySpec = PolicySpec(), videos: int = 0) -> list[dict[str, Any]]:
    """Run (or, with ``resume``, continue) episodes ``0..episodes-1`` of one estimator; returns all its records.
    With ``config.target_visibility_below``, those are the first ``episodes`` whose target is less than that
    visible (:func:`ycb_grasp.tools.screening.screened_plan`, kept beside the plan's runs).

    Writes the run folder (:meth:`EpisodeConfig.run_folder`: ``run.json``, ``episodes.jsonl``,
    ``table.md``, ``table.json``, and MP4 replays of the first ``videos`` episodes run); the run
    name is the estimator's label, plus ``+<policy label>`` for a policy other than the scripted one.
    ``backend``/``ray_address``: where the episodes run (:func:`run_episodes`); the records and the
    resume logic are the same for both backends.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    label = run_name(spec, policy)
    run_dir = config.run_folder(out, label)
    run_info = {"label": label, "estimator": spec.to_dict(), "episode_config": config.to_dict()}
    if not policy.is_default:  # runs of the scripted policy keep the run.json of earlier versions
        run_info["policy"] = policy.to_dict()
    recorded = prepare_run(run_dir, run_info, resume)
    if config.target_visibility_below is None:
        plan = [config.episode(i) for i in range(episodes)]
    else:
        from ycb_grasp.tools.screening import screened_plan

        plan = screened_plan(config, episodes, run_dir.parent, workers, backend, ray_address, progress)
    todo = _todo(plan, recorded)
    _append(run_dir, run_episodes(config, spec, todo, workers, backend, ray_address, policy, videos, run_dir),
            len(plan), len(todo), label, "episode", progress)
    records = load_records(run_dir / RECORDS)
    _check_screening(config, records)
    write_object_table(records, run_dir)
    return records


def _check_screening(config: EpisodeConfig, records: list[dict[str, Any]]) -> None:
    """Raise when a record of a screened plan has its target as visible as the screening excluded."""
    below = config.target_visibility_below
    seen = [r for r in records if below is not None and r["target_visib_fract"] >= below]
    if seen:
        r = seen[0]
        raise RuntimeError(f"episode seed {r['seed']} ({r['object']}) was screened as less than {below:g} visible but "
                           f"its run saw {r['target_visib_fract']}: this run's env builds another scene than the "
                           "screening's (an env option of the policy or estimator that changes the spawn?)")


def _todo(plan: list[Any], recorded: list[dict[str, Any]]) -> list[Any]:
    """The planned episodes (each with a ``key`` as :func:`~ycb_grasp.tools.records.record_key` makes) not recorded yet."""
    done = {record_key(r) for r in recorded}
    return [e for e in plan if e.key not in done]


def _append(run_dir: Path, records: Iterator[dict[str, Any]], total: int, todo: int, desc: str, unit: str,
            progress: bool) -> None:
    """Append each record to ``<run_dir>/episodes.jsonl`` as it arrives (flushed), with a progress bar
    showing the running success of this session's ones."""
    with (run_dir / RECORDS).open("a") as f, tqdm(total=total, initial=total - todo, desc=desc, unit=unit,
                                                   disable=not progress) as bar:
        wins, runs = 0, 0
        for rec in records:
            f.write(json.dumps(rec) + "\n")
            f.flush()
            wins, runs = wins + bool(rec["success"]), runs + 1
            bar.update()
            bar.set_postfix(success=f"{wins}/{runs}")


def evaluate_clear(config: Any, spec: EstimatorSpec, out: str | os.PathLike, workers: int = 1, resume: bool = False,
                   progress: bool = True, backend: str = "local", ray_address: str | None = None,
                   policy: PolicySpec = PolicySpec()) -> list[dict[str, Any]]:
    """Run (or continue) the clear-the-table episodes of a :class:`~ycb_grasp.tools.clear_eval.ClearConfig`;
    writes ``<out>/clear/<label>/`` (``run.json``, ``episodes.jsonl`` one record per scene and ordering,
    ``clear_table.md/json/png``) and returns all its records."""
    from ycb_grasp.tools.clear_eval import CLEAR_SCENARIO, clear_worker_runner, write_clear_table

    check_backend(backend, workers, ray_address)
    label = run_name(spec, policy)
    run_dir = Path(out) / CLEAR_SCENARIO / label
    run_info = {"label": label, "task": CLEAR_SCENARIO, "estimator": spec.to_dict(), "episode_config": config.to_dict()}
    if not policy.is_default:  # runs of the plain scripted policy keep the run.json of earlier versions
        run_info["policy"] = policy.to_dict()
    plan = config.plan()
    todo = _todo(plan, prepare_run(run_dir, run_info, resume))
    runs = map_workers(clear_worker_runner, (config, spec, policy), "run", [(e,) for e in todo], backend=backend,
                       workers=workers, address=ray_address) if todo else iter(())
    _append(run_dir, runs, len(plan), len(todo), f"clear {label}", "scene", progress)
    records = load_records(run_dir / RECORDS)
    write_clear_table(records, run_dir, label)
    return records
