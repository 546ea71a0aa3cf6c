"""Speed of YCBGrasp-v0 against bare MuJoCo on the same model (``ycb-grasp bench``, ``benchmarks/speed/bench_env.py``).

Every env measurement is paired with a bare-MuJoCo baseline on the same compiled model in the
same run, interleaved with it (per episode or per frame) so that a change of machine load hits
both alike; the reported ratio ``env time / bare time`` is the env's overhead (1.0 = none):

* **env steps** (``gym.make``, ``ee_delta``, seeded random actions): the baseline replays the
  servo targets the env commanded, from the same start state, as 50 bare ``mujoco.mj_step``
  calls per env step (plus one ``Renderer.update_scene`` + ``render()`` with ``obs_mode="rgb"``).
  The replay must end in exactly the env's state, otherwise the run fails. Physics steps/s is the
  bare loop's rate (and 50 x env steps/s for the env).
* **reset** (sampling a layout + settling, median): the baseline is the time MuJoCo's own step
  timer (``data.timer[mjTIMER_STEP]``) recorded for the physics of the final settle, i.e. what a
  bare ``mj_step`` loop over the same settle costs; the ratio adds layout sampling, the physics
  of rejected layouts (``mj_resetData`` clears the timer) and the checks.
* **render** (``env.render()``, both presets): the baseline is a second ``mujoco.Renderer`` on the
  same model and data (``update_scene`` + ``render()`` per frame); its image must equal the env's.

Times are wall-clock (``time.perf_counter``). The 1-minute load average is recorded beside each
measurement, since the machine may be shared: absolute numbers vary with load, ratios much less.
"""

from __future__ import annotations

import copy
import os
import platform
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import gymnasium as gym
import mujoco
import numpy as np
from tqdm import tqdm

from ycb_grasp import ENV_ID
from ycb_grasp.control.ee_delta import N_SUBSTEPS
from ycb_grasp.env import YCBGraspEnv
from ycb_grasp.choices import CAMERA_WH, RENDER_PRESETS

#: A 5-object scene: 3 convex hulls, 2 CoACD decompositions (mug, drill).
DEFAULT_OBJECTS = ("003_cracker_box", "006_mustard_bottle", "025_mug", "035_power_drill", "061_foam_brick")
PRESETS = RENDER_PRESETS


@dataclass(frozen=True)
class BenchConfig:
    """What to measure.

    Attributes:
        objects: names or obj_ids the env is built with (every object is compiled into the model).
        num_objects: objects spawned per episode (1..5, at most ``len(objects)``).
        camera_size: (W, H) of the camera, pixels.
        episodes: seeded episodes (resets) per env; each runs ``steps`` env steps.
        steps: ``ee_delta`` env steps per episode (each is ``N_SUBSTEPS`` = 50 physics steps of 2 ms).
        frames: frames rendered per preset (env and bare each).
        seed: seed of the first episode (episode e uses ``seed + e``) and of the random actions.
    """

    objects: tuple[str | int, ...] = DEFAULT_OBJECTS
    num_objects: int = 5
    camera_size: tuple[int, int] = CAMERA_WH
    episodes: int = 10
    steps: int = 20
    frames: int = 30
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("episodes", "steps", "frames"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")


@dataclass(frozen=True)
class Measurement:
    """One row: the env's number, the bare baseline's number, and env time / bare time."""

    name: str
    unit: str
    env: float
    bare: float
    baseline: str  # what the bare loop does
    time_ratio: float  # env time / bare time for the same work (1.0 = no overhead)
    load: float  # 1-minute load average when the measurement started


@dataclass
class BenchReport:
    config: BenchConfig
    rows: list[Measurement] = field(default_factory=list)
    build_s: dict[str, float] = field(default_factory=dict)  # env construction time per env, s
    settle_steps: list[int] = field(default_factory=list)  # physics steps of each reset's final settle
    reset_ms: list[float] = field(default_factory=list)  # each timed reset, ms
    gl_renderer: str = "unknown"
    load_start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    load_end: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def row(self, name: str) -> Measurement:
        for r in self.rows:
            if r.name == name:
                return r
        raise KeyError(f"no row {name!r}; rows are {[r.name for r in self.rows]}")

    def markdown(self) -> str:
        c = self.config
        w, h = c.camera_size
        fast, real = self.row("render ms/frame (fast)"), self.row("render ms/frame (realistic)")
        lines = [
            f"YCBGrasp-v0 speed: {c.num_objects} objects spawned from {', '.join(map(str, c.objects))}; "
            f"camera {w}x{h}; {c.episodes} episodes x {c.steps} `ee_delta` steps per env, {c.frames} frames "
            f"per render preset; seed {c.seed}.",
            f"Machine: {os.cpu_count()}-core CPU ({platform.processor() or platform.machine()}), no GPU, "
            f"MUJOCO_GL={os.environ.get('MUJOCO_GL', '(unset)')} ({self.gl_renderer}); MuJoCo {mujoco.__version__}. "
            f"Load average (1/5/15 min): {_fmt_load(self.load_start)} at start, {_fmt_load(self.load_end)} at end.",
            "",
            "| measurement | env | bare MuJoCo, same model, same run | env time / bare time | load avg (1 min) |",
            "|---|---|---|---|---|",
        ]
        for r in self.rows:
            lines.append(f"| {r.name} | {_fmt(r.env)} {r.unit} | {_fmt(r.bare)} {r.unit} ({r.baseline}) | "
                         f"{r.time_ratio:.2f} | {r.load:.2f} |")
        lines += [
            "",
            f"Render quality: `realistic` costs {real.env / fast.env:.1f}x the time of `fast` per frame "
            f"(env: {real.env:.1f} vs {fast.env:.1f} ms; bare: {real.bare:.1f} vs {fast.bare:.1f} ms).",
            "Env construction (`gym.make`, mesh loading + compile, collision cache warm): "
            + ", ".join(f"{k} {v:.1f} s" for k, v in self.build_s.items()) + ".",
            f"Reset: median {statistics.median(self.reset_ms):.1f} ms, mean {statistics.mean(self.reset_ms):.1f} ms, "
            f"max {max(self.reset_ms):.1f} ms (a rejected layout is sampled and settled again); physics steps "
            f"of the final settle: median {statistics.median(self.settle_steps):.0f} "
            f"(min {min(self.settle_steps)}, max {max(self.settle_steps)}).",
        ]
        return "\n".join(lines) + "\n"


def _fmt(x: float) -> str:
    return f"{x:.0f}" if abs(x) >= 100 else f"{x:.3g}" if abs(x) < 10 else f"{x:.1f}"


def _fmt_load(load: tuple[float, float, float]) -> str:
    return "/".join(f"{v:.2f}" for v in load)


def _load1() -> float:
    return os.getloadavg()[0]


def _make(config: BenchConfig, obs_mode: str, preset: str) -> tuple[gym.Env, float]:
    t0 = time.perf_counter()
    env = gym.make(ENV_ID, objects=list(config.objects), num_objects=config.num_objects, obs_mode=obs_mode,
                   control_mode="ee_delta", camera_size=tuple(config.camera_size), render_mode="rgb_array",
                   render_settings=preset)
    return env, time.perf_counter() - t0


def _bare_renderer(u: YCBGraspEnv) -> mujoco.Renderer:
    w, h = u.camera_size
    return mujoco.Renderer(u.model, height=h, width=w)


def _measure_steps(env: gym.Env, config: BenchConfig, renderer: mujoco.Renderer | None,
                   bar: tqdm) -> tuple[float, float, int, list[float], list[float], list[int]]:
    """(env s, bare s, env steps, reset s, final-settle physics s, final-settle steps), per episode."""
    u: YCBGraspEnv = env.unwrapped
    rng = np.random.default_rng(config.seed)
    t_env = t_bare = 0.0
    n_steps = 0
    resets, settle_s, settles = [], [], []
    for e in range(config.episodes):
        t0 = time.perf_counter()
        env.reset(seed=config.seed + e)
        resets.append(time.perf_counter() - t0)
        timer = u.data.timer[mujoco.mjtTimer.mjTIMER_STEP]
        settle_s.append(float(timer.duration))
        settles.append(int(timer.number))
        start = copy.copy(u.data)
        actions = rng.uniform(-1.0, 1.0, (config.steps, 5)).astype(np.float32)
        ctrls = []
        for a in actions:
            t0 = time.perf_counter()
            _, _, terminated, truncated, _ = env.step(a)
            t_env += time.perf_counter() - t0
            ctrls.append(u.data.ctrl.copy())
            n_steps += 1
            bar.update()
            if terminated or truncated:
                break
        d = start
        t0 = time.perf_counter()
        for ctrl in ctrls:
            d.ctrl[:] = ctrl
            for _ in range(N_SUBSTEPS):
                mujoco.mj_step(u.model, d)
            if renderer is not None:
                renderer.update_scene(d, u.index.camera)
                renderer.render()
        t_bare += time.perf_counter() - t0
        if not (np.array_equal(d.qpos, u.data.qpos) and np.array_equal(d.qvel, u.data.qvel)):
            raise RuntimeError(f"the bare replay of episode {e} diverged from the env's physics; the baseline "
                               "would not measure the same work")
    return t_env, t_bare, n_steps, resets, settle_s, settles


def _measure_render(env: gym.Env, config: BenchConfig, bar: tqdm) -> tuple[float, float]:
    """(env ms/frame, bare ms/frame), frames interleaved, after one warm-up frame each."""
    u: YCBGraspEnv = env.unwrapped
    env.reset(seed=config.seed)
    renderer = _bare_renderer(u)
    try:
        renderer.update_scene(u.data, u.index.camera)
        bare_image = renderer.render()
        env_image = env.render()
        if not np.array_equal(bare_image, env_image):
            raise RuntimeError("the bare Renderer's image differs from env.render(); the baseline would not "
                               "render the same scene")
        t_env = t_bare = 0.0
        for _ in range(config.frames):
            t0 = time.perf_counter()
            renderer.update_scene(u.data, u.index.camera)
            renderer.render()
            t_bare += time.perf_counter() - t0
            t0 = time.perf_counter()
            env.render()
            t_env += time.perf_counter() - t0
            bar.update()
    finally:
        renderer.close()
    return t_env / config.frames * 1e3, t_bare / config.frames * 1e3


def _gl_renderer_name(u: YCBGraspEnv) -> str:
    """GL_RENDERER string of the off-screen context (e.g. Mesa's llvmpipe), read while it is current."""
    from OpenGL import GL

    renderer = _bare_renderer(u)
    try:
        renderer.update_scene(u.data, u.index.camera)
        renderer.render()  # makes its context current
        return GL.glGetString(GL.GL_RENDERER).decode()
    finally:
        renderer.close()


def run_benchmark(config: BenchConfig = BenchConfig(), progressbar: bool = True,
                  log: Callable[[str], None] = lambda s: None) -> BenchReport:
    """Measure the env against bare MuJoCo (see the module docstring); ``log`` gets one line per phase."""
    report = BenchReport(config=config, load_start=os.getloadavg())
    w, h = config.camera_size
    step_total = config.episodes * config.steps
    bar = tqdm(total=2 * step_total + 2 * config.frames, desc="bench", unit="it", disable=not progressbar)
    with bar:
        log("env steps, state obs")
        env, report.build_s["state/fast"] = _make(config, "state", "fast")
        try:
            load = _load1()
            t_env, t_bare, n, resets, settle_s, settles = _measure_steps(env, config, None, bar)
            report.gl_renderer = _gl_renderer_name(env.unwrapped)
            dt_bare_step = t_bare / (n * N_SUBSTEPS)
            report.rows.append(Measurement("physics steps/s", "steps/s", n * N_SUBSTEPS / t_env, 1.0 / dt_bare_step,
                                           "`mj_step` loop", t_env / t_bare, load))
            report.rows.append(Measurement("env steps/s (state obs)", "steps/s", n / t_env, n / t_bare,
                                           f"{N_SUBSTEPS} x `mj_step`", t_env / t_bare, load))
            report.settle_steps = settles
            report.reset_ms = [t * 1e3 for t in resets]
            reset_ms = statistics.median(resets) * 1e3
            settle_ms = statistics.median(settle_s) * 1e3
            report.rows.append(Measurement("reset ms (median)", "ms", reset_ms, settle_ms,
                                           "`mj_step` time of the final settle", reset_ms / settle_ms, load))
            log("render, fast preset")
            load = _load1()
            env_ms, bare_ms = _measure_render(env, config, bar)
            fast = Measurement("render ms/frame (fast)", "ms", env_ms, bare_ms,
                               "`update_scene` + `Renderer.render()`", env_ms / bare_ms, load)
        finally:
            env.close()

        log(f"env steps, rgb obs {w}x{h}")
        env, report.build_s["rgb/fast"] = _make(config, "rgb", "fast")
        try:
            load = _load1()
            renderer = _bare_renderer(env.unwrapped)
            try:
                renderer.update_scene(env.unwrapped.data, env.unwrapped.index.camera)
                renderer.render()  # warm-up outside the timing: GL context and texture upload
                t_env, t_bare, n, *_ = _measure_steps(env, config, renderer, bar)
            finally:
                renderer.close()
            report.rows.append(Measurement(f"env steps/s (rgb obs {w}x{h})", "steps/s", n / t_env, n / t_bare,
                                           f"{N_SUBSTEPS} x `mj_step` + `Renderer.render()`", t_env / t_bare, load))
        finally:
            env.close()
        report.rows.append(fast)

        log("render, realistic preset")
        env, report.build_s["state/realistic"] = _make(config, "state", "realistic")
        try:
            load = _load1()
            env_ms, bare_ms = _measure_render(env, config, bar)
            report.rows.append(Measurement("render ms/frame (realistic)", "ms", env_ms, bare_ms,
                                           "`update_scene` + `Renderer.render()`", env_ms / bare_ms, load))
        finally:
            env.close()
    report.load_end = os.getloadavg()
    return report


def parse_objects(values: Sequence[str] | None) -> tuple[str | int, ...]:
    """CLI object arguments (any form :func:`ycbv.obj_id_of` reads) -> the config's tuple (default: DEFAULT_OBJECTS)."""
    if not values:
        return DEFAULT_OBJECTS
    return tuple(values)
