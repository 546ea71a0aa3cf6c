"""A stable-baselines3 vector env of pose envs whose estimates come from ONE estimator in the main process.

:class:`BatchedEstimateVecEnv` runs each env (physics, rendering, observation, scoring) in a worker
process of its own, as ``SubprocVecEnv(start_method="spawn")`` does, but not the estimator: each
worker's env is built with a :class:`RemoteEstimator`, whose ``estimate(rgb, K)`` sends the frame
(the (H, W, 3) uint8 image, its (3, 3) K in pixels and the (4, 4) OpenCV camera -> world pose of the
camera that took it, metres) to the main process and waits. The main process collects the frames of
all the workers that asked, estimates them in one
:meth:`~ycb_grasp.estimators.base.PoseEstimator.estimate_batch` call (one network call for
``yolopose``), each under its own camera pose (a view), and hands each worker its raw estimates and
the seconds of that call. The env then builds the slots, the observation, the target's ADD / ADD-S
and the info in its own :class:`~ycb_grasp.perception.Perception`, by the same code as with the
estimator in the env: nothing else moves out of the env, and no random number is drawn in another
order, so an episode gives the observation and outcome the same seed gives a plain env with the same
estimator (``tests/test_vector_env.py``).

The estimator must be one that the main process can run for every env: it reads only the image, K
and the camera pose (plus the table height, sent by the workers at start), never the simulator's
state, and keeps no per-episode randomness (it does not override ``reset``). An estimator that reads the
episode's target (``reads_target``: ``yolopose`` with a ``target_score_threshold``) gets each frame's
target with it. The others (``oracle``, ``noisy``, ``offset``: they read the worker's simulator) are built
in each worker, with the same name and arguments, and run there as in a plain env;
:attr:`BatchedEstimateVecEnv.batched` says which.

``estimator_latency`` in the info of a batched estimate is the wall-clock seconds of the batch call
that computed it (all the frames of that call report the same), not the wait in the worker.

    from ycb_grasp.vector import BatchedEstimateVecEnv, pose_env_factory

    make = pose_env_factory(control_mode="grasp", camera_size=(320, 240))   # picklable (spawned workers)
    venv = BatchedEstimateVecEnv([make, make], "yolopose")   # 2 workers, one yolopose in this process
    obs = venv.reset()

Each factory is called in its worker with the estimator to build its env with (``estimator=``); it may
wrap the env (e.g. :class:`~ycb_grasp.policies.target_grasp.TargetGraspWrapper`, ``Monitor``). The
env must be a ``YCBGrasp`` env with ``obs_mode="pose"`` that uses that estimator (ValueError at start
otherwise). Needs stable-baselines3 (``pip install ycb-grasp[rl]``).
"""

from __future__ import annotations

import multiprocessing as mp
import time
import traceback
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cloudpickle
import gymnasium as gym
import numpy as np

try:
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices
except ImportError as err:  # pragma: no cover - the [rl] extra is missing
    raise ImportError("ycb_grasp.vector needs stable-baselines3: pip install ycb-grasp[rl]") from err

from ycb_grasp.estimators import PoseEstimator, make_estimator
from ycb_grasp.vector_worker import EnvFactory, Frame, RemoteEstimator, batchable, pose_env_factory, worker

__all__ = ["BatchedEstimateVecEnv", "EnvFactory", "EstimateTimes", "Frame", "RemoteEstimator", "WorkerError",
           "batchable", "pose_env_factory"]

class _Calibration:
    """What the main process's estimator may read of "its env" (bind): the table height and, outside a
    view, a camera pose; every batched frame comes with its own camera pose (a view)."""

    def __init__(self, T_world_cam: np.ndarray, table_height: float) -> None:
        self.T_world_cam = np.asarray(T_world_cam, dtype=np.float64)
        self.table_height = float(table_height)
        self.object_models: tuple = ()

    @property
    def unwrapped(self) -> "_Calibration":
        return self


class WorkerError(RuntimeError):
    """An exception in a worker (its traceback is in the message)."""


@dataclass
class EstimateTimes:
    """Where the main process's time in the workers' commands went (wall-clock seconds).

    Attributes:
        calls, frames: batch calls of the estimator and the frames they estimated.
        seconds: in those calls.
        wait_seconds: waiting for the workers (their physics, rendering, observations, and the pipes).
    """

    calls: int = 0
    frames: int = 0
    seconds: float = 0.0
    wait_seconds: float = 0.0


class BatchedEstimateVecEnv(VecEnv):
    """SB3 ``VecEnv`` of pose envs in spawned workers with one estimator in this process (module docstring).

    Args:
        env_fns: one :data:`EnvFactory` per env (called in its worker with the estimator to use;
            :func:`pose_env_factory` makes one; a closure must be picklable by cloudpickle).
        estimator: a registered estimator name (default ``"yolopose"``) or a :class:`PoseEstimator`
            instance for this process (it must be :func:`batchable`; the vector env closes it).
        estimator_kwargs: keyword arguments of ``make_estimator`` for a name.
        start_method: how workers start: ``"spawn"`` (default) or ``"forkserver"`` (``"fork"`` is refused:
            a forked worker cannot open a GL context once this process has one).
        worker_threads: thread counts of each worker (OpenMP, BLAS and Mesa llvmpipe's render
            threads, ``LP_NUM_THREADS``); None leaves the libraries' defaults (one per core each).
        batch: ``"all"`` (default): each round of a step estimates one frame of every worker that asks,
            in one call, once all have asked; ``"ready"``: the frames that have arrived whenever the
            estimator is free (a worker still in its physics does not hold up the others' estimates,
            but a call may hold fewer frames). The attribute :attr:`batch` may be changed between steps.
    """

    def __init__(self, env_fns: Sequence[EnvFactory], estimator: str | PoseEstimator = "yolopose",
                 estimator_kwargs: dict[str, Any] | None = None, start_method: str = "spawn",
                 worker_threads: int | None = 1, batch: str = "all") -> None:
        env_fns = list(env_fns)
        self.batch = batch
        if not env_fns or not all(callable(f) for f in env_fns):
            raise ValueError("BatchedEstimateVecEnv needs a non-empty list of env factories (callables taking the estimator)")
        if start_method not in ("spawn", "forkserver"):
            raise ValueError(f"start_method must be 'spawn' or 'forkserver', got {start_method!r} (a forked worker "
                             "cannot render once this process has opened a GL context)")
        if worker_threads is not None and (int(worker_threads) != worker_threads or worker_threads < 1):
            raise ValueError(f"worker_threads must be a positive integer or None, got {worker_threads!r}")
        if isinstance(estimator, PoseEstimator):
            if estimator_kwargs:
                raise ValueError("estimator_kwargs only apply to an estimator given by name, not an instance")
            if not batchable(estimator):
                raise ValueError(f"the {estimator.name!r} instance reads the simulator or keeps per-episode randomness, "
                                 "so one instance cannot serve every worker; pass its name to build one per worker")
            self.estimator: PoseEstimator | None = estimator
        elif isinstance(estimator, str):
            built = make_estimator(estimator, **(estimator_kwargs or {}))
            self.estimator = built if batchable(built) else None
            if self.estimator is None:
                built.close()
        else:
            raise ValueError(f"estimator must be a name or a PoseEstimator instance, got {type(estimator).__name__}")
        #: True: one estimator in this process serves all workers; False: each worker runs its own.
        self.batched = self.estimator is not None
        #: The batch calls of this process's estimator (none when not :attr:`batched`) and the waits for the workers.
        self.estimate_times = EstimateTimes()
        in_worker = None if self.batched else (estimator, dict(estimator_kwargs or {}))
        self.waiting, self.closed = False, False
        ctx = mp.get_context(start_method)
        self.remotes, work_remotes = zip(*[ctx.Pipe() for _ in env_fns])
        self.processes = []
        for work_remote, remote, fn in zip(work_remotes, self.remotes, env_fns):
            process = ctx.Process(target=worker, args=(work_remote, remote, cloudpickle.dumps(fn), in_worker,
                                                       worker_threads), daemon=True)
            process.start()
            self.processes.append(process)
            work_remote.close()
        try:
            ready = self._gather(list(self.remotes))
        except Exception:
            self._terminate()
            raise
        observation_space, action_space, T_world_cam, table_height = ready[0]
        if any(r[3] != table_height for r in ready):
            self._terminate()
            raise ValueError(f"the envs' tables differ in height ({[r[3] for r in ready]} m); one estimator needs one table")
        if self.estimator is not None:
            self.estimator.bind(_Calibration(T_world_cam, table_height))
        super().__init__(len(env_fns), observation_space, action_space)

    @property
    def batch(self) -> str:
        """``"all"`` or ``"ready"``: which frames each estimate call takes (the class docstring)."""
        return self._batch

    @batch.setter
    def batch(self, value: str) -> None:
        if value not in ("all", "ready"):
            raise ValueError(f"batch must be 'all' or 'ready', got {value!r}")
        self._batch = value

    # ------------------------------------------------------------------ the estimate round trips
    def _gather(self, remotes: list[Any]) -> list[Any]:
        """The result of each remote's command; meanwhile the frames they send are estimated: with
        ``batch="all"`` one frame of every worker still busy in one call per round, with ``"ready"``
        the frames that have arrived whenever the estimator is free."""
        results: list[Any] = [None] * len(remotes)
        errors: list[str] = []
        pending = list(range(len(remotes)))  # the remotes whose next message is awaited
        while pending:
            frames: list[tuple[int, Frame]] = []
            start = time.perf_counter()
            if self.batch == "all":
                ready = pending
            else:
                arrived = mp.connection.wait([remotes[i] for i in pending])
                ready = [i for i in pending if remotes[i] in arrived]
            for i in ready:
                try:
                    kind, payload = remotes[i].recv()
                except EOFError:
                    kind, payload = "error", "the worker process exited"
                if kind == "frame":
                    frames.append((i, payload))
                elif kind == "result":
                    results[i] = payload
                else:
                    errors.append(f"worker {i}: {payload}")
            self.estimate_times.wait_seconds += time.perf_counter() - start
            if frames:
                for (i, _), reply in zip(frames, self._estimate(frames)):
                    remotes[i].send(reply)
            asked = {i for i, _ in frames}  # they await their estimates' answer; the others are done
            pending = [i for i in pending if i not in ready or i in asked]
        if errors:
            raise WorkerError("\n".join(errors))
        return results

    def _estimate(self, frames: list[tuple[int, Frame]]) -> list[tuple[str, Any]]:
        """One ``estimate_batch`` over the frames; per frame ``("estimates", (list, seconds))``, or
        ``("failed", traceback)`` for all when the call raised."""
        if self.estimator is None:
            return [("failed", "this vector env runs its estimator in the workers; a worker asked for an estimate")] * len(frames)
        start = time.perf_counter()
        try:
            targets = {"targets": [f.target_obj_id for _, f in frames]} if self.estimator.reads_target else {}
            out = self.estimator.estimate_batch([f.rgb for _, f in frames], [f.K for _, f in frames],
                                                [f.T_world_cam for _, f in frames], **targets)
        except Exception:
            return [("failed", traceback.format_exc())] * len(frames)
        seconds = time.perf_counter() - start
        self.estimate_times.calls += 1
        self.estimate_times.frames += len(frames)
        self.estimate_times.seconds += seconds
        return [("estimates", (estimates, seconds)) for estimates in out]

    def _call(self, command: str, data: Any, indices: VecEnvIndices = None) -> list[Any]:
        remotes = [self.remotes[i] for i in self._get_indices(indices)]
        for remote in remotes:
            remote.send((command, data))
        return self._gather(remotes)

    # ------------------------------------------------------------------ the VecEnv API
    def reset(self):
        for i, remote in enumerate(self.remotes):
            remote.send(("reset", (self._seeds[i], self._options[i])))
        obs, self.reset_infos = zip(*self._gather(list(self.remotes)))
        self._reset_seeds()
        self._reset_options()
        return _stack_obs(obs, self.observation_space)

    def step_async(self, actions: np.ndarray) -> None:
        for remote, action in zip(self.remotes, actions):
            remote.send(("step", action))
        self.waiting = True

    def step_wait(self):
        try:
            results = self._gather(list(self.remotes))
        finally:
            self.waiting = False
        obs, rewards, dones, infos, self.reset_infos = zip(*results)
        return _stack_obs(obs, self.observation_space), np.stack(rewards), np.stack(dones), infos

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            return [None for _ in self.remotes]
        return self._call("render", None)

    def has_attr(self, attr_name: str) -> bool:
        return all(self._call("has_attr", attr_name))

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return self._call("get_attr", attr_name, indices)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._call("set_attr", (attr_name, value), indices)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any) -> list[Any]:
        return self._call("env_method", (method_name, method_args, method_kwargs), indices)

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return self._call("is_wrapped", wrapper_class, indices)

    def close(self) -> None:
        """Close the workers' envs and this process's estimator; idempotent."""
        if self.closed:
            return
        try:
            if self.waiting:
                self._gather(list(self.remotes))
            self._call("close", None)
        finally:
            self._terminate()

    def _terminate(self) -> None:
        for remote in self.remotes:
            remote.close()  # a worker still waiting for a command reads EOF and exits
        for process in self.processes:
            process.join(timeout=10)
            if process.is_alive():
                process.terminate()
        if self.estimator is not None:
            self.estimator.close()
        self.closed = True


def _stack_obs(obs: Sequence[Any], space: gym.spaces.Space) -> Any:
    if isinstance(space, gym.spaces.Dict):
        return {key: np.stack([o[key] for o in obs]) for key in space.spaces}
    if isinstance(space, gym.spaces.Tuple):
        return tuple(np.stack([o[i] for o in obs]) for i in range(len(space.spaces)))
    return np.stack(obs)
