"""Scripted grasp benchmark: :class:`ycb_grasp.policies.scripted.ScriptedGraspPolicy` with ground-truth poses.

Per scenario, 210 seeded ``ee_delta`` episodes (10 per object: episode ``i`` has seed ``S + i``
and targets object ``i % 21``) run through ``ycb_grasp.tools.evaluate`` with the ``oracle`` estimator:
the target's exact camera-frame pose (``env.unwrapped.target_pose_cam()``) and the other
objects' poses are handed to the policy once, after reset, as an estimator's output would be.

Scenarios: ``clutter`` (the env's default: the target plus 0-4 other objects) and ``alone``
(the target only). Episodes run in ``--workers`` spawned processes and are appended to
``benchmarks/results/scripted_grasp/<scenario>/oracle/episodes.jsonl`` as they finish; rerunning
the command skips the (object, seed) episodes already there.

Then every failed episode is replayed in this process (same seed and policy, so the same
outcome) while the gripper's contacts are watched, to name why it failed. Writes
``benchmarks/results/scripted_grasp.md`` / ``.json`` (per-object success per scenario, each
failure with its reason, and the objects no parallel-jaw grasp lifted in any episode) and the
bar plot ``scripted_grasp.png``.

    python benchmarks/experiments/scripted_grasp.py                        # clutter and alone, 2 workers
    python benchmarks/experiments/scripted_grasp.py --scenarios clutter --episodes 42
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from ycb_grasp.sim.objects import NAMES, find_model_files, models_root, spec
from ycb_grasp.tools.episodes import EpisodeConfig, EstimatorSpec
from ycb_grasp.tools.evaluate import evaluate
from ycb_grasp.tools.report import group_stats

RESULTS = Path(__file__).resolve().parents[1] / "results"
SCENARIOS = {"clutter": None, "alone": (1, 1)}  # num_objects of EpisodeConfig (None: the env's 1..5)


def _load() -> str:
    return "/".join(f"{v:.2f}" for v in os.getloadavg())


def run_scenario(name: str, episodes: int, seed: int, workers: int, out: Path) -> tuple[list[dict[str, Any]], float, int]:
    """Run (or resume) one scenario; returns (records, wall seconds, episodes run now)."""
    config = EpisodeConfig(num_objects=SCENARIOS[name], seed=seed, control_mode="ee_delta")
    run_dir = out / name
    jsonl = run_dir / "oracle" / "episodes.jsonl"
    before = len(jsonl.read_text().splitlines()) if jsonl.is_file() else 0
    start = time.perf_counter()
    records = evaluate(config, EstimatorSpec("oracle"), episodes, run_dir, workers=workers, resume=True)
    return records, time.perf_counter() - start, len(records) - before


class Diagnoser:
    """Replays failed episodes with ground-truth poses and names the failure from the gripper's contacts."""

    def __init__(self, num_objects: tuple[int, int] | None) -> None:
        from ycb_grasp.env import YCBGraspEnv
        from ycb_grasp.policies.scripted import ScriptedGraspPolicy

        self.env = YCBGraspEnv(num_objects=num_objects)
        self.policy = ScriptedGraspPolicy(self.env)

    def __call__(self, record: dict[str, Any]) -> str:
        from ycb_grasp.policies.planner import NoGraspError

        env, policy = self.env, self.policy
        obs, _ = env.reset(seed=record["seed"], options={"target": record["object"]})
        t = env.target_index
        names = [m.name for m in env.object_models]
        T = env.target_pose_cam()
        others = [(env.object_pose_cam(i)[:3, :3], env.object_pose_cam(i)[:3, 3], env.object_models[i])
                  for i in env.active if i != t]
        try:
            policy.reset(T[:3, :3], T[:3, 3], env.object_models[t], others)
        except NoGraspError as err:
            return f"no grasp: {err}"
        start = env.object_pose_world(t)[:3, 3].copy()
        at_close, info, phase = None, {}, policy.phase
        for _ in range(200):
            obs, _, terminated, truncated, info = env.step(policy.act(obs))
            if policy.phase != phase and phase == "close":
                c = env.gripper.contacts(env.data)
                moved = float(np.linalg.norm(env.object_pose_world(t)[:3, 3] - start))
                at_close = (t in c.left_pad and t in c.right_pad, sorted(names[i] for i in c.gripper - {t}), moved)
            phase = policy.phase
            if terminated or truncated:
                break
        if info.get("success"):
            return "not reproduced (the replay succeeded)"
        if "physics_error" in info:
            return f"physics error: {info['physics_error']}"
        if at_close is None:
            return f"time limit in phase {policy.phase!r} (waypoint not reached)"
        held, touching, moved = at_close
        c = env.gripper.contacts(env.data)
        others_now = sorted(names[i] for i in c.gripper - {t})
        if touching or others_now:
            return f"another object touches the gripper ({', '.join(sorted(set(touching + others_now)))})"
        if not held:
            return f"pads closed without both touching the target (target moved {100 * moved:.1f} cm before closing)"
        return f"slipped after closing (lift {info['lift'] * 100:.1f} cm at the end)"

    def close(self) -> None:
        self.env.close()


def object_rows(results: dict[str, list[dict[str, Any]]]) -> list[dict[str, Any]]:
    rows = []
    for name in NAMES:
        row: dict[str, Any] = {"object": name}
        for scen, recs in results.items():
            rs = [r for r in recs if r["object"] == name]
            row[scen] = {"successes": sum(r["success"] for r in rs), "episodes": len(rs)}
        rows.append(row)
    return rows


def markdown(report: dict[str, Any]) -> str:
    scen = list(report["scenarios"])
    lines = ["# Scripted grasp with ground-truth poses", "",
             f"`ScriptedGraspPolicy`, `ee_delta` control, oracle poses; {report['episodes']} episodes per scenario "
             f"(episode i: seed {report['seed']} + i, target object i mod 21). Machine: {report['machine']}.", "",
             "| Object | " + " | ".join(scen) + " |", "|---|" + "---:|" * len(scen)]
    for row in report["objects"]:
        lines.append(f"| {row['object']} | " + " | ".join(f"{row[s]['successes']}/{row[s]['episodes']}" for s in scen) + " |")
    tot = [report["scenarios"][s]["total"] for s in scen]
    lines.append("| **ALL** | " + " | ".join(f"**{t['successes']}/{t['episodes']} = {t['success_rate']:.1f} %**" for t in tot) + " |")
    lines += ["", "| Scenario | success % (95 % CI) | wall time | episodes run in that time | load avg before -> after |",
              "|---|---|---|---|---|"]
    for s in scen:
        r = report["scenarios"][s]
        t = r["total"]
        lines.append(f"| {s} | {t['success_rate']:.1f} ({t['ci95'][0]:.1f}-{t['ci95'][1]:.1f}) | {r['wall_s']:.0f} s | "
                     f"{r['episodes_run_now']} | {r['load_before']} -> {r['load_after']} |")
    lines += ["", "## Objects no parallel-jaw grasp lifted in any episode", ""]
    never = report["never_lifted"]
    lines += [f"- {o['object']}: {o['reason']}" for o in never] or ["None: every object was lifted in at least one episode."]
    lines += ["", "## Failed episodes and why (replayed with contact inspection)", ""]
    if not report["failures"]:
        lines.append("None.")
    else:
        lines += ["| Scenario | Object | Seed | Objects on table | Reason |", "|---|---|---:|---:|---|"]
        lines += [f"| {f['scenario']} | {f['object']} | {f['seed']} | {f['num_objects']} | {f['reason']} |"
                  for f in report["failures"]]
    lines += ["", f"Command: `{report['command']}`"]
    return "\n".join(lines) + "\n"


def plot(report: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scen = list(report["scenarios"])
    rows = report["objects"]
    x = np.arange(len(rows))
    width = 0.8 / len(scen)
    fig, ax = plt.subplots(figsize=(12, 4.5))
    for k, s in enumerate(scen):
        rates = [100.0 * r[s]["successes"] / max(1, r[s]["episodes"]) for r in rows]
        total = report["scenarios"][s]["total"]["success_rate"]
        ax.bar(x + (k - (len(scen) - 1) / 2) * width, rates, width, label=f"{s} ({total:.1f} % overall)")
    ax.axhline(90, color="grey", lw=0.8, ls="--")
    ax.set_xticks(x, [r["object"] for r in rows], rotation=60, ha="right", fontsize=8)
    ax.set_ylim(0, 105)
    ax.set_ylabel("grasp success (%)")
    ax.set_title(f"ScriptedGraspPolicy with ground-truth poses ({report['episodes']} episodes per scenario)")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenarios", nargs="+", choices=list(SCENARIOS), default=list(SCENARIOS))
    p.add_argument("--episodes", type=int, default=210, help="episodes per scenario (default: 210 = 10 per object)")
    p.add_argument("--seed", type=int, default=0, help="seed of episode 0 (default: 0)")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default: 2)")
    p.add_argument("--out", type=Path, default=RESULTS, help="results folder (default: benchmarks/results)")
    args = p.parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")
    root = models_root()  # fail here, not in the workers, when the models are missing
    for name in NAMES:
        find_model_files(root, spec(name))
    out = args.out / "scripted_grasp"
    report: dict[str, Any] = {
        "episodes": args.episodes, "seed": args.seed, "command": shlex.join(["python", *sys.argv]),
        "machine": f"{os.cpu_count()}-core CPU ({platform.machine()}), no GPU", "scenarios": {}, "failures": []}
    results = {}
    for name in args.scenarios:
        load_before = _load()
        records, wall, ran = run_scenario(name, args.episodes, args.seed, args.workers, out)
        results[name] = records
        report["scenarios"][name] = {"total": group_stats(records), "wall_s": wall, "episodes_run_now": ran,
                                     "load_before": load_before, "load_after": _load(),
                                     "num_objects": SCENARIOS[name] or "env default (1, 5)"}
        failed = [r for r in records if not r["success"]]
        if failed:
            diagnose = Diagnoser(SCENARIOS[name])
            try:
                for r in tqdm(sorted(failed, key=lambda r: (r["object"], r["seed"])), desc=f"replay {name} failures"):
                    report["failures"].append({"scenario": name, "object": r["object"], "seed": r["seed"],
                                               "num_objects": r["num_objects"], "reason": diagnose(r)})
            finally:
                diagnose.close()
    report["objects"] = object_rows(results)
    report["never_lifted"] = [
        {"object": row["object"], "reason": "; ".join(sorted({f["reason"] for f in report["failures"]
                                                              if f["object"] == row["object"]}))}
        for row in report["objects"] if all(row[s]["successes"] == 0 for s in results)]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "scripted_grasp.json").write_text(json.dumps(report, indent=2))
    (args.out / "scripted_grasp.md").write_text(markdown(report))
    plot(report, args.out / "scripted_grasp.png")
    print(markdown(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
