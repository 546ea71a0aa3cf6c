"""The fixed scene set of the clear-the-table task: 20 settled layouts of 5 YCB-V objects.

SceneReplica (Khargonkar et al., arXiv 2306.15620) fixes 20 scenes of 5 YCB objects, chosen from
many candidates, so that every method is scored on the same tables. This module builds such a set
in simulation by a documented, seeded procedure, and stores it as package data
(``ycb_grasp/assets/clear_scenes_v1.json``) so that the set never changes under a user:

1. **Candidates.** ``n_candidates`` (default 200) scenes: candidate ``c`` draws 5 distinct objects
   of the 21 and a resting layout on the pick task's spawn box (:meth:`World.spawn
   <ycb_grasp.sim.world.World.spawn>`: footprints 8 mm apart, settled by the physics) from
   ``numpy.random.default_rng([seed, c])``.
2. **Selection.** Greedy and deterministic, :func:`select_diverse`: the next scene is the candidate
   that adds the most uses of the objects used least so far (so all 21 objects appear about
   equally often: 100 slots / 21 objects = 4-5 times each), ties broken by the largest Jaccard
   distance of its object set to the sets already chosen, then by the candidate index.

The stored poses are model-frame poses in the table frame (position in metres, quaternion w x y z).
``version`` names the set; a new procedure or object set is a new version (a new file), never an edit.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

SCENE_SET_VERSION = 1
SCENES_FILE = f"clear_scenes_v{SCENE_SET_VERSION}.json"
N_SCENES, OBJECTS_PER_SCENE, N_CANDIDATES = 20, 5, 200
#: Seed of the stored set (SceneReplica's arXiv number).
GENERATION_SEED = 2306_15620


@dataclass(frozen=True)
class SceneObject:
    """One object of a scene: its full YCB name and resting model-frame pose (table frame)."""

    name: str
    pos: tuple[float, float, float]  # m
    quat: tuple[float, float, float, float]  # w, x, y, z


@dataclass(frozen=True)
class ClearScene:
    """A settled layout: ``index`` in its set and the objects, in obj_id order."""

    index: int
    objects: tuple[SceneObject, ...]

    @property
    def names(self) -> list[str]:
        return [o.name for o in self.objects]


def select_diverse(candidates: list[list[str]], n: int) -> list[int]:
    """Indices of ``n`` candidates chosen greedily (module docstring, step 2)."""
    if n > len(candidates):
        raise ValueError(f"cannot choose {n} scenes from {len(candidates)} candidates")
    counts: dict[str, int] = {}
    chosen: list[int] = []
    for _ in range(n):
        def score(c: int) -> tuple[float, float, int]:
            objs = set(candidates[c])
            least = min((counts.get(o, 0) for o in {x for cand in candidates for x in cand}), default=0)
            gain = sum(1 for o in objs if counts.get(o, 0) <= least)
            distance = min((1 - len(objs & set(candidates[k])) / len(objs | set(candidates[k])) for k in chosen),
                           default=1.0)
            return (gain, distance, -c)

        best = max((c for c in range(len(candidates)) if c not in chosen), key=score)
        chosen.append(best)
        for o in candidates[best]:
            counts[o] = counts.get(o, 0) + 1
    return chosen


def generate_scenes(seed: int = GENERATION_SEED, n_scenes: int = N_SCENES, n_candidates: int = N_CANDIDATES,
                    models_root: str | os.PathLike | None = None, progress: bool = True) -> list[ClearScene]:
    """Build a scene set by the module's procedure (about 1 s a candidate on 2 cores)."""
    from tqdm import tqdm

    from ycb_grasp.sim.camera import YCBV_WH
    from ycb_grasp.sim.objects import NAMES
    from ycb_grasp.sim.scene import RenderSettings
    from ycb_grasp.sim.world import World
    from ycb_grasp.tasks.pick import PickTask

    world = World(list(NAMES), YCBV_WH, RenderSettings.from_name("fast"), models_root)
    task = PickTask(world)
    layouts: list[dict[int, tuple[np.ndarray, np.ndarray]]] = []
    try:
        for c in tqdm(range(n_candidates), desc="candidate scenes", disable=not progress):
            rng = np.random.default_rng([seed, c])
            task.reset(rng, (OBJECTS_PER_SCENE, OBJECTS_PER_SCENE), None, frozenset())
            layouts.append(world.layout())
        names = [world.object_models[i].name for i in range(len(world.object_models))]
    finally:
        world.close()
    picked = select_diverse([[names[i] for i in lay] for lay in layouts], n_scenes)
    return [ClearScene(k, tuple(SceneObject(names[i], tuple(round(float(v), 6) for v in pos),
                                            tuple(round(float(v), 6) for v in quat))
                                for i, (pos, quat) in layouts[c].items()))
            for k, c in enumerate(picked)]


def scenes_to_json(scenes: list[ClearScene], seed: int, n_candidates: int) -> dict[str, Any]:
    return {"version": SCENE_SET_VERSION, "seed": seed, "n_candidates": n_candidates,
            "scenes": [{"index": s.index, "objects": [{"name": o.name, "pos": list(o.pos), "quat": list(o.quat)}
                                                       for o in s.objects]} for s in scenes]}


def scenes_from_json(data: dict[str, Any]) -> list[ClearScene]:
    try:
        return [ClearScene(int(s["index"]), tuple(SceneObject(o["name"], tuple(o["pos"]), tuple(o["quat"]))
                                                  for o in s["objects"])) for s in data["scenes"]]
    except (KeyError, TypeError) as err:
        raise ValueError(f"not a clear-task scene set (missing or malformed {err}); write one with "
                         "ycb_grasp.tasks.clear_scenes.generate_scenes") from err


def load_scenes(path: str | os.PathLike | None = None) -> list[ClearScene]:
    """The stored scene set (default: the package's ``clear_scenes_v1.json``), or the file ``path``."""
    if path is None:
        text = resources.files("ycb_grasp.assets").joinpath(SCENES_FILE).read_text()
    else:
        text = Path(path).read_text()
    return scenes_from_json(json.loads(text))
