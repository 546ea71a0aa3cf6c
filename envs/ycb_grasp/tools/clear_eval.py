"""The clear-the-table evaluation (``ycb-grasp evaluate --scenario clear``): one record per scene and ordering.

Episodes: every scene of the set (``--scenes N``: the first N) in every ordering; episode ``i``
clears scene ``i mod N`` in ordering ``orderings[i // N]`` with env seed ``seed + i`` (the seed
draws the ``random`` ordering's permutation and the estimator's per-episode randomness). The
scripted policy plans each attempt on the estimates of the image taken after the previous one.

A record (:meth:`ClearRunner.run`) holds ``scene``, ``ordering``, ``seed``, ``episode``,
``estimator``, ``scenario`` (``"clear"``), ``num_objects``, ``cleared`` (fraction placed),
``grasped`` and ``placed`` (counts), ``off_table`` (names), ``success`` (every object placed),
``seconds`` (wall-clock of the episode) and ``picks``: one entry per attempt with ``object``,
``grasped``, ``placed``, ``failure`` (a cause of :mod:`ycb_grasp.tasks.outcome`, ``place_failed``
when the object was held but did not rest in the zone, or ``no_target``), ``detail``, ``add``,
``add_s``, ``detected``, ``latency_s``, ``moved`` and ``off_table``. With the scripted policy's second
look (``--second-look``) each entry adds the fixed view's ``target_visib_fract`` (before the attempt) and
the fields of :mod:`ycb_grasp.tools.look_records`, and the record adds ``deferred`` (names of the objects
put back once because no view was confident, or the fixed camera's estimate missed them) and
``deferrals`` (per deferral: ``object``, ``target_visib_fract`` and the look fields).

The table (:func:`write_clear_table`) is SceneReplica's (arXiv 2306.15620, Table 2): per scene
and ordering, pick-and-place and grasp successes out of 5, and the totals out of 100 per
ordering, beside the real-robot leaderboard's numbers (:data:`SCENEREPLICA`), which are a
reference, not a comparison of like with like (a real Fetch robot and real images there).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym

from ycb_grasp import CLEAR_ENV_ID
from ycb_grasp.choices import CAMERA_WH, CLEAR_ORDERINGS, RENDER_PRESETS
from ycb_grasp.policies.api import DeferTarget, PolicyFailure, make_policy, policy_env_kwargs
from ycb_grasp.tasks.clear_scenes import N_SCENES

CLEAR_SCENARIO = "clear"
#: Orderings the evaluation runs (``policy`` needs a policy that chooses; the scripted one does not).
EVAL_ORDERINGS = tuple(o for o in CLEAR_ORDERINGS if o != "policy")
#: SceneReplica's real-robot results, out of 100: method -> ordering -> (pick-and-place, grasp).
SCENEREPLICA = {
    "PoseCNN (model-based)": {"nearest_first": (48, 50), "random": (38, 44)},
    "PoseRBPF (model-based)": {"nearest_first": (58, 64), "random": (59, 59)},
    "MSMFormer + Contact-GraspNet (model-free)": {"nearest_first": (57, 65), "random": (61, 70)},
}


@dataclass(frozen=True)
class ClearEpisode:
    index: int
    seed: int
    scene: int
    ordering: str

    @property
    def key(self) -> tuple:
        """The key of its record (:func:`ycb_grasp.tools.records.record_key`)."""
        return ("scene", self.scene, self.ordering, self.seed)


@dataclass(frozen=True)
class ClearConfig:
    """What fixes the clear episodes (identical configs give identical episodes).

    Attributes:
        scenes: how many scenes of the set (the first ``scenes``), 1..20.
        orderings: the orderings to run, each over every scene.
        scene_seed: None = the stored set; else a fresh set drawn from this seed.
        retries: extra attempts per object.
        seed: env seed of episode 0.
        camera_size, render_settings: the image the estimator sees.
    """

    scenes: int = N_SCENES
    orderings: tuple[str, ...] = ("nearest_first",)
    scene_seed: int | None = None
    retries: int = 0
    seed: int = 0
    camera_size: tuple[int, int] = CAMERA_WH
    render_settings: str = "fast"

    def __post_init__(self) -> None:
        object.__setattr__(self, "orderings", tuple(self.orderings))
        object.__setattr__(self, "camera_size", tuple(int(v) for v in self.camera_size))
        if not 1 <= self.scenes <= N_SCENES:
            raise ValueError(f"scenes must be in 1..{N_SCENES} (the set holds {N_SCENES}), got {self.scenes}")
        bad = [o for o in self.orderings if o not in EVAL_ORDERINGS]
        if bad or not self.orderings or len(set(self.orderings)) != len(self.orderings):
            raise ValueError(f"orderings must be distinct names of {list(EVAL_ORDERINGS)}, got {list(self.orderings)}")
        if self.retries < 0:
            raise ValueError(f"retries must be >= 0, got {self.retries}")
        if self.render_settings not in RENDER_PRESETS:
            raise ValueError(f"render_settings={self.render_settings!r} is not a preset; use one of {list(RENDER_PRESETS)}")

    def plan(self) -> list[ClearEpisode]:
        return [ClearEpisode(i, self.seed + i, i % self.scenes, self.orderings[i // self.scenes])
                for i in range(self.scenes * len(self.orderings))]

    def to_dict(self) -> dict[str, Any]:
        return {"scenario": CLEAR_SCENARIO, **json.loads(json.dumps(asdict(self)))}


class ClearRunner:
    """One ``YCBClear-v0`` env per ordering, the estimator and the scripted policy; plays clear episodes."""

    def __init__(self, config: ClearConfig, spec: Any, policy: Any) -> None:
        from ycb_grasp.tools.episodes import run_name

        self.config, self.spec = config, spec
        if policy.name != "scripted":
            raise ValueError("the clear evaluation drives the scripted policy (with or without --second-look); "
                             f"--policy {policy.name} is not supported with --scenario clear")
        self.policy = make_policy(policy.name, **policy.kwargs)
        self.second_look = bool(getattr(self.policy, "second_look", False))
        self.label = run_name(spec, policy)
        self.envs = {o: gym.make(CLEAR_ENV_ID, ordering=o, retries=config.retries, scene_seed=config.scene_seed,
                                 estimator=spec.name, estimator_kwargs=spec.kwargs, camera_size=config.camera_size,
                                 render_settings=config.render_settings,
                                 **policy_env_kwargs(policy.name, policy.kwargs)) for o in config.orderings}

    def run(self, episode: ClearEpisode) -> dict[str, Any]:
        from ycb_grasp.tools.look_records import look_fields

        start = time.perf_counter()
        env = self.envs[episode.ordering]
        obs, info = env.reset(seed=episode.seed, options={"scene": episode.scene})
        u, done = env.unwrapped, False
        extras, deferrals = [], []  # per attempt: the second look's fields; per deferral: the same
        while not done:
            extra = {"target_visib_fract": round(u.target_visible_fraction(), 4)} if self.second_look else {}
            missed = u.target_estimate is None
            if missed and self.second_look and self.policy.look_config.defer and u.can_defer():
                deferrals.append({"object": u.object_models[u.target_index].name, **extra, **look_fields(env, None)})
                obs, info = u.defer("the fixed camera's estimate missed the target")
                continue
            if missed and not self.policy.rescues_missed:  # with a rescue, the policy looks from the wrist
                if self.second_look:
                    extra.update(look_fields(env, None))
                obs, _, term, trunc, info = u.skip("missed")
            else:
                try:
                    self.policy.reset(env, obs)
                except DeferTarget as why:
                    deferrals.append({"object": u.object_models[u.target_index].name, **extra,
                                      **look_fields(env, self.policy.look_report)})
                    obs, info = u.defer(why.detail)
                    continue
                except PolicyFailure as err:
                    if self.second_look:
                        extra.update(look_fields(env, self.policy.look_report))
                    obs, _, term, trunc, info = u.skip(err.kind, err.detail)
                else:
                    if self.second_look:
                        extra.update(look_fields(env, self.policy.look_report))
                    obs, _, term, trunc, info = env.step(self.policy.act(obs))
            extras.append(extra)
            done = term or trunc
        picks = [{**p, **e} for p, e in zip(info["picks"], extras)]
        rec = {"scene": episode.scene, "ordering": episode.ordering, "seed": episode.seed, "episode": episode.index,
               "estimator": self.label, "scenario": CLEAR_SCENARIO, "num_objects": len(u.clear.state.objects),
               "cleared": info["cleared"], "grasped": sum(p["grasped"] for p in picks),
               "placed": sum(p["placed"] for p in picks), "off_table": info["off_table"],
               "success": info["cleared"] == 1.0, "seconds": round(time.perf_counter() - start, 3),
               "physics_error": info.get("physics_error"), "picks": picks}
        if self.second_look:
            rec.update(deferred=info["deferred"], deferrals=deferrals)
        return rec

    def close(self) -> None:
        for env in self.envs.values():
            env.close()


def clear_worker_runner(config: ClearConfig, spec: Any, policy: Any, threads: int | None = None) -> ClearRunner:
    """The runner of one worker of :func:`ycb_grasp.tools.backends.map_workers` (threads as for the pick runs)."""
    from ycb_grasp.tools.episodes import limit_threads

    return limit_threads(threads, lambda: ClearRunner(config, spec, policy))


# ---------------------------------------------------------------------- the table
def clear_table(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Per scene and ordering: grasp and pick-and-place successes (of the scene's objects); totals per ordering."""
    orderings = sorted({r["ordering"] for r in records}, key=lambda o: EVAL_ORDERINGS.index(o))
    scenes = sorted({r["scene"] for r in records})
    cell = {(r["scene"], r["ordering"]): r for r in records}
    rows = [{"scene": s, **{o: ({"placed": cell[(s, o)]["placed"], "grasped": cell[(s, o)]["grasped"],
                                 "objects": cell[(s, o)]["num_objects"]} if (s, o) in cell else None)
                            for o in orderings}} for s in scenes]
    totals = {o: {"placed": sum(cell[k]["placed"] for k in cell if k[1] == o),
                  "grasped": sum(cell[k]["grasped"] for k in cell if k[1] == o),
                  "objects": sum(cell[k]["num_objects"] for k in cell if k[1] == o),
                  "seconds_per_scene": sum(cell[k]["seconds"] for k in cell if k[1] == o)
                  / max(1, sum(1 for k in cell if k[1] == o))} for o in orderings}
    return {"orderings": orderings, "rows": rows, "totals": totals, "scenereplica": SCENEREPLICA}


def clear_table_markdown(table: dict[str, Any], label: str) -> str:
    orderings = table["orderings"]
    head = "| scene | " + " | ".join(f"{o}: pick-and-place / grasp" for o in orderings) + " |"
    lines = [f"# Clear the table: {label}", "", "Successes out of the scene's objects (5), per scene and ordering.",
             "", head, "|---|" + "---|" * len(orderings)]
    for row in table["rows"]:
        cells = [f"{c['placed']} / {c['grasped']}" if c else "-" for c in (row[o] for o in orderings)]
        lines.append(f"| {row['scene']} | " + " | ".join(cells) + " |")
    tot = table["totals"]
    lines.append("| **total** | " + " | ".join(f"**{tot[o]['placed']} / {tot[o]['grasped']}** of {tot[o]['objects']}"
                                               for o in orderings) + " |")
    lines += ["", "SceneReplica's real-robot leaderboard (Fetch robot, real images; out of 100, pick-and-place / grasp), "
              "for reference, not a comparison of like with like:", "",
              "| method | " + " | ".join(orderings) + " |", "|---|" + "---|" * len(orderings)]
    for method, by in SCENEREPLICA.items():
        lines.append(f"| {method} | " + " | ".join("{} / {}".format(*by[o]) if o in by else "-" for o in orderings) + " |")
    return "\n".join(lines) + "\n"


def write_clear_table(records: list[dict[str, Any]], run_dir: str | os.PathLike, label: str) -> dict[str, Any]:
    """``clear_table.md``, ``clear_table.json`` and ``clear_table.png`` in ``run_dir``."""
    from ycb_grasp.tools.report import pyplot

    run_dir = Path(run_dir)
    table = clear_table(records)
    (run_dir / "clear_table.json").write_text(json.dumps(table, indent=2))
    (run_dir / "clear_table.md").write_text(clear_table_markdown(table, label))
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.5))
    names = [label, *SCENEREPLICA]
    width = 0.8 / len(table["orderings"])
    for k, o in enumerate(table["orderings"]):
        t = table["totals"][o]
        ours = 100.0 * t["placed"] / max(1, t["objects"])
        vals = [ours, *(SCENEREPLICA[m].get(o, (0, 0))[0] for m in SCENEREPLICA)]
        ax.bar([x + k * width for x in range(len(names))], vals, width, label=o)
    ax.set_xticks([x + width * (len(table["orderings"]) - 1) / 2 for x in range(len(names))])
    ax.set_xticklabels([n.replace(" (", "\n(") for n in names], fontsize=7)
    ax.set_ylabel("pick-and-place success (%)")
    ax.set_ylim(0, 100)
    ax.set_title("Clear the table (ours: simulation; SceneReplica: real robot)", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(run_dir / "clear_table.png", dpi=120)
    plt.close(fig)
    return table
