"""Episodes screened by how hidden their target is (``ycb-grasp evaluate --target-visibility-below V``).

Occluded targets are a small share of a scenario's episodes (in ``clutter`` about one target in ten is less
than 90 % visible), too few in one run to tell whether a method gains where occlusion is high. A screened plan
runs only those: the candidates are the scenario's own episodes in order (candidate ``i``: seed ``seed + i``,
target ``objects[i % n]``, :meth:`~ycb_grasp.tools.episodes.EpisodeConfig.episode`); each is reset (the spawn
only: no estimator runs) and kept when its target's visible fraction in the fixed camera's image (what the
records hold as ``target_visib_fract``) is below ``V``, until the plan holds the episodes asked for. A kept
episode is the one an unscreened run of that seed and target plays: the same scene, the same record key.

The screening runs on the evaluation's backend and workers and is kept beside the runs of the plan
(``<out>/<scenario>-visib<V>/plan-<digest of the episode configuration>.json``: the candidates screened and those
kept, with their visible fractions, and as ``unsettled`` the candidates whose layout did not settle, which have no
scene and are never kept), so the runs of other estimators and policies on the same plan, a resumed run
and a longer one screen only candidates not seen before. The scene of an episode does not depend on the
estimator or the policy (the wrist camera a second look adds included), so the screen builds the env without
either; :func:`ycb_grasp.tools.evaluate.evaluate` checks every record against the screening.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

from ycb_grasp.tools.backends import map_workers
from ycb_grasp.tools.episodes import Episode, EpisodeConfig

#: candidates screened per episode asked for, at most, before the screening gives up
MAX_CANDIDATES_PER_EPISODE = 100


class VisibilityScreen:
    """One worker's env, built as the evaluation's but without an estimator; :meth:`visibility` resets it to a
    candidate episode."""

    def __init__(self, config: EpisodeConfig) -> None:
        self.config = config
        self.env = config.make_env("state")

    def visibility(self, index: int) -> tuple[int, float | None]:
        """(``index``, the target's visible fraction at reset, 0..1) of candidate episode ``index``; None when
        that seed's layout does not settle (:class:`~ycb_grasp.tasks.pick.LayoutError`: it has no scene)."""
        from ycb_grasp.tasks.pick import LayoutError

        e = self.config.episode(index)
        try:
            self.env.reset(seed=e.seed, options={"target": e.target})
        except LayoutError:
            return index, None
        return index, round(self.env.unwrapped.target_visible_fraction(), 4)

    def close(self) -> None:
        self.env.close()


def screening_worker(config: EpisodeConfig, threads: int | None = None) -> VisibilityScreen:
    """The screen of one worker (:func:`ycb_grasp.tools.backends.map_workers`; no torch runs, ``threads`` unused)."""
    return VisibilityScreen(config)


def plan_file(config: EpisodeConfig, folder: str | os.PathLike) -> Path:
    """``<folder>/plan-<digest>.json``: the screening of ``config``'s candidates (digest of its ``to_dict()``)."""
    digest = hashlib.sha256(json.dumps(config.to_dict(), sort_keys=True).encode()).hexdigest()[:12]
    return Path(folder) / f"plan-{digest}.json"


def screened_plan(config: EpisodeConfig, count: int, folder: str | os.PathLike, workers: int = 1,
                  backend: str = "local", ray_address: str | None = None, progress: bool = True) -> list[Episode]:
    """The first ``count`` candidate episodes whose target is less than ``config.target_visibility_below``
    visible, as episodes ``0..count-1`` of the plan (their seeds and targets the candidates'); the screening is
    read from and written to :func:`plan_file` in ``folder`` (the plan's folder of runs).

    Raises:
        ValueError: when ``count * MAX_CANDIDATES_PER_EPISODE`` candidates hold fewer such episodes.
    """
    below = config.target_visibility_below
    if below is None:
        raise ValueError("screened_plan needs an EpisodeConfig with target_visibility_below set")
    path = plan_file(config, folder)
    state = _load(path, config)
    limit = count * MAX_CANDIDATES_PER_EPISODE
    if len(state["kept"]) < count and state["screened"] < limit:
        _screen(config, state, count, limit, path, workers, backend, ray_address, progress)
    kept = state["kept"][:count]
    if len(kept) < count:
        raise ValueError(f"only {len(state['kept'])} of the first {state['screened']} {config.scenario} episodes "
                         f"(seeds {config.seed}..) have a target less than {below:g} visible, {count} were asked "
                         "for: ask for fewer episodes, raise --target-visibility-below, or use a scenario with more "
                         "occlusion (clutter)")
    return [Episode(i, k["seed"], k["target"]) for i, k in enumerate(kept)]


def _screen(config: EpisodeConfig, state: dict[str, Any], count: int, limit: int, path: Path,
            workers: int, backend: str, ray_address: str | None, progress: bool) -> None:
    """Screen candidates from ``state["screened"]`` on, in order, until ``count`` are kept or ``limit`` are
    screened; ``state`` (and ``path``, written at each kept episode and at the end) keep the longest fully
    screened prefix, also when interrupted."""
    from tqdm import tqdm

    below = config.target_visibility_below
    done: dict[int, float | None] = {}
    results = map_workers(screening_worker, (config,), "visibility",
                          [(i,) for i in range(state["screened"], limit)], backend=backend, workers=workers,
                          address=ray_address)
    bar = tqdm(total=count, initial=min(len(state["kept"]), count), desc=f"screening (target < {below:g} visible)",
               unit="episode", disable=not progress)
    try:
        for index, visible in results:
            done[index] = visible
            while state["screened"] in done and len(state["kept"]) < count:
                i = state["screened"]
                fraction = done.pop(i)
                if fraction is None:  # no scene: listed, never kept
                    state.setdefault("unsettled", []).append(i)
                elif fraction < below:
                    e = config.episode(i)
                    state["kept"].append({"candidate": i, "seed": e.seed, "target": e.target,
                                          "target_visib_fract": fraction})
                    bar.update()
                state["screened"] = i + 1
                if fraction is not None and fraction < below:
                    _save(path, state)  # a kill loses no kept episode
                bar.set_postfix(screened=state["screened"])
            if len(state["kept"]) >= count:
                break
    finally:
        results.close()  # stops the workers when the plan is full before every candidate was screened
        bar.close()
        _save(path, state)


def _load(path: Path, config: EpisodeConfig) -> dict[str, Any]:
    if not path.is_file():
        return {"episode_config": config.to_dict(), "screened": 0, "kept": []}
    state = json.loads(path.read_text())
    if state.get("episode_config") != config.to_dict():
        raise ValueError(f"{path} holds the screening of another episode configuration ({state.get('episode_config')}"
                         f" against {config.to_dict()}): remove it, or use another --out")
    return state


def _save(path: Path, state: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(state, indent=1) + "\n")
    os.replace(tmp, path)
