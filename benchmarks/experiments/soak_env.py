"""Soak run of YCBGrasp-v0: resident memory and renderer (GL) contexts over many episodes and env lifetimes.

1. **Episodes**: one env (``obs_mode="rgb"``, ``ee_delta``, ``render_mode="rgb_array"``) runs
   ``--episodes`` seeded episodes, each ``reset`` + ``--steps`` random steps (every observation is
   a rendered image) + one ``env.render()``. Every ``--every`` episodes it records the RSS
   (psutil), the live GL contexts (``mujoco.gl_context.GLContext`` instances alive after
   ``gc.collect()``: MuJoCo drops its reference when a renderer is closed), the open
   :class:`ycb_grasp.sim.render.OffscreenRenderer` objects and the open file descriptors.
2. **Create/close**: ``--cycles`` times ``gym.make`` + reset + render + ``close()`` + ``del``;
   after each close the same counters are recorded.

Pass when: RSS grows by less than ``--threshold-mb`` over the last 400 episodes (from episode
``episodes - 400``, or the first sample if fewer were run, to the end); exactly one GL context
and one open renderer at every sample of part 1; none after every close in part 2; and RSS
grows by less than ``--threshold-mb`` from the 5th create/close cycle to the last.
Writes ``soak_env.md`` (summary and samples) and ``soak_env_rss.png`` (RSS vs episode and
vs cycle) to ``--out-dir``; exits 1 on failure.

    MUJOCO_GL=egl python benchmarks/experiments/soak_env.py                   # 500 episodes, all 21 objects, 640x480
"""

from __future__ import annotations

import argparse
import gc
import os
import platform
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from mujoco import gl_context  # noqa: E402
import numpy as np  # noqa: E402
import psutil  # noqa: E402
from tqdm import tqdm  # noqa: E402

from ycb_grasp import ENV_ID  # noqa: E402
from ycb_grasp.sim.render import OffscreenRenderer  # noqa: E402
from ycb_grasp.tools.bench import parse_objects  # noqa: E402
from ycb_grasp.choices import CAMERA_WH, RENDER_PRESETS

RESULTS = Path(__file__).resolve().parents[1] / "results"
MB = 2**20
LAST_EPISODES = 400
CYCLE_WARMUP = 5


@dataclass(frozen=True)
class Sample:
    """Counters at one point: after ``at`` episodes (part 1) or create/close cycles (part 2)."""

    at: int
    rss_mb: float
    gl_contexts: int
    open_renderers: int
    fds: int
    load1: float


def sample(at: int) -> Sample:
    gc.collect()
    objects = gc.get_objects()
    contexts = sum(isinstance(o, gl_context.GLContext) for o in objects)
    renderers = sum(isinstance(o, OffscreenRenderer) and o.is_open for o in objects)
    proc = psutil.Process()
    return Sample(at, proc.memory_info().rss / MB, contexts, renderers, proc.num_fds(), os.getloadavg()[0])


def make_env(args: argparse.Namespace) -> gym.Env:
    objects = None if args.objects is None else list(parse_objects(args.objects))
    return gym.make(ENV_ID, objects=objects, obs_mode="rgb", control_mode="ee_delta",
                    camera_size=tuple(args.camera_size), render_mode="rgb_array", render_settings=args.render_quality)


def soak_episodes(args: argparse.Namespace) -> list[Sample]:
    env = make_env(args)
    samples = []
    rng = np.random.default_rng(args.seed)
    try:
        for e in tqdm(range(args.episodes + 1), desc="episodes", unit="ep"):
            if e % args.every == 0 and e > 0:
                samples.append(sample(e))
            if e == args.episodes:
                break
            env.reset(seed=args.seed + e)
            for a in rng.uniform(-1.0, 1.0, (args.steps, 5)).astype(np.float32):
                _, _, terminated, truncated, _ = env.step(a)
                if terminated or truncated:
                    break
            env.render()
    finally:
        env.close()
    return samples


def create_close(args: argparse.Namespace) -> tuple[list[Sample], list[Sample]]:
    """(samples while an env is open after its first render, samples after its close), one each per cycle."""
    opened, closed = [], []
    for c in tqdm(range(1, args.cycles + 1), desc="create/close", unit="env"):
        env = make_env(args)
        env.reset(seed=args.seed + c)
        env.render()
        opened.append(sample(c))
        env.close()
        del env
        closed.append(sample(c))
    return opened, closed


def rss_growth(samples: list[Sample], start_at: int) -> tuple[float, Sample, Sample]:
    first = next(s for s in samples if s.at >= start_at)
    return samples[-1].rss_mb - first.rss_mb, first, samples[-1]


def _rss_limits(samples: list[Sample], threshold: float) -> tuple[float, float]:
    """y range that shows the data and at least +-threshold around the first sample (no zoom into noise)."""
    rss = [s.rss_mb for s in samples]
    return min(min(rss), rss[0] - threshold) - 5, max(max(rss), rss[0] + threshold) + 5


def plot(episodes: list[Sample], closed: list[Sample], path: Path, every: int, threshold: float) -> None:
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4), gridspec_kw={"width_ratios": [2, 1]})
    ax1.plot([s.at for s in episodes], [s.rss_mb for s in episodes], "o-", ms=3, label="RSS")
    ax1.set_xlabel("episode")
    ax1.set_ylabel("RSS (MiB)")
    ax1.set_title(f"YCBGrasp-v0 soak: RSS every {every} episodes")
    ax1.set_ylim(*_rss_limits(episodes, threshold))
    twin = ax1.twinx()
    twin.step([s.at for s in episodes], [s.gl_contexts for s in episodes], "r--", where="post", label="GL contexts")
    twin.set_ylabel("live GL contexts", color="r")
    twin.set_ylim(-0.5, 3.5)
    ax2.plot([s.at for s in closed], [s.rss_mb for s in closed], "o-", ms=3)
    ax2.set_xlabel("create/close cycle")
    ax2.set_ylabel("RSS after close (MiB)")
    ax2.set_ylim(*_rss_limits(closed, threshold))
    ax2.set_title("env create -> render -> close")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=500)
    ap.add_argument("--steps", type=int, default=3, help="random ee_delta steps per episode")
    ap.add_argument("--every", type=int, default=25, help="episodes between samples")
    ap.add_argument("--cycles", type=int, default=20, help="env create/close cycles")
    ap.add_argument("--objects", nargs="+", default=None, help="objects of the env (default: all 21)")
    ap.add_argument("--camera-size", type=int, nargs=2, default=CAMERA_WH)
    ap.add_argument("--render-quality", choices=RENDER_PRESETS, default="fast")
    ap.add_argument("--threshold-mb", type=float, default=50.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out-dir", type=Path, default=RESULTS)
    args = ap.parse_args()
    if args.episodes < 2 * args.every or args.cycles <= CYCLE_WARMUP:
        ap.error(f"need --episodes >= 2 x --every (at least two samples) and --cycles > {CYCLE_WARMUP}")

    load0, t0 = os.getloadavg(), time.perf_counter()
    episodes = soak_episodes(args)
    opened, closed = create_close(args)
    minutes, load1 = (time.perf_counter() - t0) / 60, os.getloadavg()

    growth, first, last = rss_growth(episodes, max(episodes[0].at, args.episodes - LAST_EPISODES))
    cycle_growth, cfirst, clast = rss_growth(closed, CYCLE_WARMUP)
    checks = [
        (f"RSS growth, episodes {first.at} -> {last.at}: {growth:+.1f} MiB (< {args.threshold_mb:.0f})",
         growth < args.threshold_mb),
        ("GL contexts / open renderers at every episode sample: "
         f"{sorted({s.gl_contexts for s in episodes})} / {sorted({s.open_renderers for s in episodes})} (exactly 1)",
         all(s.gl_contexts == 1 and s.open_renderers == 1 for s in episodes)),
        ("GL contexts / open renderers with one env open, per cycle: "
         f"{sorted({s.gl_contexts for s in opened})} / {sorted({s.open_renderers for s in opened})} (exactly 1)",
         all(s.gl_contexts == 1 and s.open_renderers == 1 for s in opened)),
        ("GL contexts / open renderers after each close: "
         f"{sorted({s.gl_contexts for s in closed})} / {sorted({s.open_renderers for s in closed})} (0)",
         all(s.gl_contexts == 0 and s.open_renderers == 0 for s in closed)),
        (f"RSS growth after close, cycles {cfirst.at} -> {clast.at}: {cycle_growth:+.1f} MiB "
         f"(< {args.threshold_mb:.0f})", cycle_growth < args.threshold_mb),
    ]
    passed = all(ok for _, ok in checks)

    args.out_dir.mkdir(parents=True, exist_ok=True)
    png = args.out_dir / "soak_env_rss.png"
    plot(episodes, closed, png, args.every, args.threshold_mb)
    w, h = args.camera_size
    objects = "all 21 objects" if args.objects is None else ", ".join(args.objects)
    lines = [
        f"# YCBGrasp-v0 soak: {'PASS' if passed else 'FAIL'}", "",
        f"{args.episodes} episodes (reset + {args.steps} random `ee_delta` steps with rgb obs + `env.render()`), "
        f"rgb {w}x{h}, `{args.render_quality}` preset, {objects}, seed {args.seed}; then {args.cycles} env "
        f"create/reset/render/close cycles. {minutes:.1f} min on a {os.cpu_count()}-core CPU "
        f"({platform.processor() or platform.machine()}), no GPU, MUJOCO_GL={os.environ['MUJOCO_GL']}; "
        f"load average (1/5/15 min) {'/'.join(f'{v:.2f}' for v in load0)} at start, "
        f"{'/'.join(f'{v:.2f}' for v in load1)} at end.", "",
        *[f"- {'PASS' if ok else 'FAIL'}: {text}" for text, ok in checks], "",
        f"Plot: `{png.name}`.", "",
        "| after | RSS MiB | GL contexts | open renderers | open fds | load avg (1 min) |", "|---|---|---|---|---|---|",
        *[f"| episode {s.at} | {s.rss_mb:.1f} | {s.gl_contexts} | {s.open_renderers} | {s.fds} | {s.load1:.2f} |"
          for s in episodes],
        *[f"| cycle {o.at}: open / closed | {o.rss_mb:.1f} / {c.rss_mb:.1f} | {o.gl_contexts} / {c.gl_contexts} | "
          f"{o.open_renderers} / {c.open_renderers} | {o.fds} / {c.fds} | {c.load1:.2f} |"
          for o, c in zip(opened, closed)],
        "", f"Command: `{shlex.join(['python', 'benchmarks/experiments/soak_env.py', *sys.argv[1:]])}`",
    ]
    text = "\n".join(lines) + "\n"
    (args.out_dir / "soak_env.md").write_text(text)
    print(text)
    return 0 if passed else 1


if __name__ == "__main__":
    sys.exit(main())
