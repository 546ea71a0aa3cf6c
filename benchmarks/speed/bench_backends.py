"""Episodes/s of ``ycb-grasp evaluate`` on the local backend (1 and 2 workers) and on Ray (2 actors), same episodes.

Each configuration runs the same seeded episodes (``--estimator``, default oracle) into its own
temporary ``--out``; wall-clock time includes starting the workers (and, for Ray, a local
instance on 127.0.0.1), so the per-episode overhead of Ray is ``(t_ray - t_local2) / episodes``.
The records of every configuration must be equal (all fields but ``latency_s``), else the run fails.
Writes ``<out>/backends_speed.md`` / ``.json``.

    python benchmarks/speed/bench_backends.py --episodes 40
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

from ycb_grasp.tools.episodes import EpisodeConfig, EstimatorSpec
from ycb_grasp.tools.evaluate import evaluate
from ycb_grasp.choices import CONTROL_MODES

RESULTS = Path(__file__).resolve().parents[1] / "results"
RUNS = (("local", 1), ("local", 2), ("ray", 2))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--estimator", default="oracle")
    parser.add_argument("--control-mode", default="ee_delta", choices=CONTROL_MODES)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    config = EpisodeConfig(control_mode=args.control_mode)
    spec = EstimatorSpec(args.estimator)
    rows, reference = [], None
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        for backend, workers in RUNS:
            start = time.perf_counter()
            records = evaluate(config, spec, args.episodes, Path(tmp) / f"{backend}{workers}", workers=workers,
                               backend=backend, progress=False)
            seconds = time.perf_counter() - start
            same = sorted(({k: v for k, v in r.items() if k != "latency_s"} for r in records), key=lambda r: r["episode"])
            if reference is None:
                reference = same
            elif same != reference:
                raise SystemExit(f"{backend} x{workers}: records differ from the local 1-worker run")
            rows.append({"backend": backend, "workers": workers, "seconds": seconds,
                         "episodes_per_s": args.episodes / seconds,
                         "successes": sum(bool(r["success"]) for r in records)})
    local2 = next(r for r in rows if r["backend"] == "local" and r["workers"] == 2)
    ray2 = next(r for r in rows if r["backend"] == "ray")
    overhead = (ray2["seconds"] - local2["seconds"]) / args.episodes
    lines = [f"`ycb-grasp evaluate` backends: {args.episodes} episodes of `{args.estimator}`, {args.control_mode} "
             f"control, all 21 objects, 640x480. Machine: {os.cpu_count()}-core CPU ({platform.machine()}); "
             f"load average before {'/'.join(f'{v:.2f}' for v in load_before)}, after "
             f"{'/'.join(f'{v:.2f}' for v in os.getloadavg())}. Wall clock includes starting the workers.", "",
             "| backend | workers | wall s | episodes/s | x local 1 worker | successes |", "|---|---:|---:|---:|---:|---:|"]
    base = rows[0]["episodes_per_s"]
    for r in rows:
        lines.append(f"| {r['backend']} | {r['workers']} | {r['seconds']:.1f} | {r['episodes_per_s']:.2f} | "
                     f"{r['episodes_per_s'] / base:.2f} | {r['successes']}/{args.episodes} |")
    lines += ["", f"Records equal across the three runs (all fields but latency_s). Ray's overhead over local "
              f"with 2 workers: {overhead * 1000:.0f} ms per episode (start-up included).", "",
              f"Command: `python benchmarks/speed/bench_backends.py --episodes {args.episodes} --control-mode {args.control_mode}`"]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "backends_speed.md").write_text("\n".join(lines) + "\n")
    (args.out / "backends_speed.json").write_text(json.dumps({"rows": rows, "overhead_s_per_episode": overhead}, indent=2) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
