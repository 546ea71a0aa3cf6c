"""Ray backend of ``ycb-grasp evaluate`` and ``ycb-grasp render-dataset`` (``--backend ray``).

The work is the local backend's, cut the same way: one evaluation episode or one dataset scene
per Ray task, run by actors that each build their env (and estimator, or scene renderer) once.
Seeds depend only on the episode or scene, so the records and files equal a local run's; the
driver writes the records and skips what an earlier run (either backend) finished, so resuming
works across backends. An actor whose process dies is restarted and its task retried
(:data:`MAX_RETRIES` times); the driver records each episode once, when its result arrives.

Without an address a local Ray instance starts on this machine, bound to 127.0.0.1, with the
dashboard and usage reporting off. With ``address`` (``ray start --head`` on a head node, then
``--ray-address HEAD:6379``) the tasks run on the cluster; every node needs this package
installed and the YCB models at ``$YCB_GRASP_MODELS`` (render-dataset also needs ``--out`` on
storage every node sees).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import argparse

    from ycb_grasp.tools.evaluate import Episode, EpisodeConfig, EstimatorSpec, PolicySpec
    from ycb_grasp.tools.render_dataset import RenderConfig

BACKENDS = ("local", "ray")
MAX_RETRIES = 3
INSTALL_HINT = ('--backend ray needs Ray, which is not installed: pip install -e ".[ray]" '
                '(or pip install "ray[default]")')
OBJECT_STORE_BYTES = 256 * 1024 ** 2  # records and scene ids are small; keep /dev/shm free for MuJoCo and torch


def import_ray():
    """The ``ray`` module, or a RuntimeError that says how to install it."""
    try:
        import ray
    except ImportError as err:
        raise RuntimeError(INSTALL_HINT) from err
    return ray


@contextmanager
def ray_session(address: str | None = None, num_cpus: int | None = None):
    """Connect to the cluster at ``address``, or start a loopback-only local instance; shut it down after.

    An instance that is already initialised (e.g. a test's) is used as it is and left running.
    """
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # before importing ray: no usage reporting
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    common = dict(include_dashboard=False, logging_level="warning", log_to_driver=True)
    if address:
        ray.init(address=address, **common)
    else:
        ray.init(num_cpus=num_cpus, _node_ip_address="127.0.0.1", object_store_memory=OBJECT_STORE_BYTES, **common)
    try:
        yield ray
    finally:
        ray.shutdown()


def add_backend_arguments(p: "argparse.ArgumentParser") -> None:
    """``--backend`` and ``--ray-address`` (shared by evaluate and render-dataset)."""
    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local: processes on this machine; ray: Ray actors, one task per episode/scene "
                        '(pip install -e ".[ray]") (default: local)')
    p.add_argument("--ray-address", default=None, metavar="ADDR",
                   help="--backend ray: address of a running Ray cluster, e.g. HEAD:6379 "
                        "(default: start a local instance on 127.0.0.1)")


def backend_session(args: "argparse.Namespace"):
    """The Ray session ``--backend ray`` asks for (a no-op context for local); ValueError naming a stray flag."""
    from contextlib import nullcontext

    if args.ray_address and args.backend != "ray":
        raise ValueError("--ray-address only applies to --backend ray")
    if args.backend != "ray":
        return nullcontext()
    return ray_session(args.ray_address, num_cpus=None if args.ray_address else args.workers)


def _map_on_actors(address: str | None, workers: int, cls: type, init_args: tuple, items: list,
                   call: str, args_of) -> Iterator[Any]:
    """Results of ``actor.<call>(*args_of(item))`` for every item, in completion order, on ``workers``
    actors of ``cls(*init_args)`` that are restarted (and their task retried) when their process dies."""
    if not items:
        return
    with ray_session(address, num_cpus=None if address else max(workers, 1)) as ray:
        from ray.util import ActorPool

        actor = ray.remote(num_cpus=1, max_restarts=MAX_RETRIES, max_task_retries=MAX_RETRIES)(cls)
        actors = [actor.remote(*init_args) for _ in range(min(workers, len(items)))]
        try:
            yield from ActorPool(actors).map_unordered(lambda a, item: getattr(a, call).remote(*args_of(item)), items)
        finally:
            for a in actors:
                ray.kill(a)


class EpisodeActor:
    """One worker of the evaluation: an :class:`~ycb_grasp.tools.evaluate.EpisodeRunner` built once."""

    def __init__(self, config: "EpisodeConfig", spec: "EstimatorSpec", policy: "PolicySpec") -> None:
        from ycb_grasp.tools.evaluate import worker_runner

        self.runner = worker_runner(config, spec, policy, torch_threads=1)  # an actor holds one CPU

    def run(self, episode: "Episode") -> dict[str, Any]:
        return self.runner.run(episode)


def ray_run_episodes(config: "EpisodeConfig", spec: "EstimatorSpec", episodes: list["Episode"], workers: int,
                     address: str | None, policy: "PolicySpec") -> Iterator[dict[str, Any]]:
    """Records of ``episodes`` in completion order, from ``workers`` Ray actors."""
    return _map_on_actors(address, workers, EpisodeActor, (config, spec, policy), episodes, "run", lambda e: (e,))


class SceneActor:
    """One worker of render-dataset: a :class:`~ycb_grasp.tools.render_dataset.SceneRenderer` built once."""

    def __init__(self, config: "RenderConfig", models_root: str | None) -> None:
        from ycb_grasp.tools.render_dataset import SceneRenderer

        self.renderer = SceneRenderer(config, models_root)

    def render(self, folder: str, scene_id: int, n_images: int) -> int:
        """Render one scene into ``folder`` (the scene's files are written atomically, last one last)."""
        return sum(1 for _ in self.renderer.render_scene(Path(folder), scene_id, n_images))


def ray_render_scenes(config: "RenderConfig", split_dir: Path, scenes: list[tuple[int, int]], workers: int,
                      models_root: str | os.PathLike | None = None, address: str | None = None) -> Iterator[int]:
    """Render ``scenes`` ((scene_id, n_images) pairs) into ``split_dir`` on Ray; yields images per finished scene."""
    root = None if models_root is None else str(models_root)
    return _map_on_actors(address, workers, SceneActor, (config, root), scenes, "render",
                          lambda s: (str(split_dir / f"{s[0]:06d}"), s[0], s[1]))
