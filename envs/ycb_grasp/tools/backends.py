"""Where work runs: the backends of ``ycb-grasp evaluate`` and ``ycb-grasp render-dataset``.

One interface, :func:`map_workers`: build a worker ``factory(*init_args, threads=N)`` once per
worker and call ``worker.<method>(*item)`` for every item, yielding the results in completion
order. The caller passes its own (picklable, module-level) factory, so this module imports no
runner back.

* ``local``: one worker in this process, or ``workers`` spawned processes (``multiprocessing``
  spawn context), each holding ``cpu_count // workers`` threads.
* ``ray``: ``workers`` Ray actors of one CPU each, on this machine or a cluster. An actor whose
  process dies is restarted and its task retried (:data:`MAX_RETRIES` times).

Without an address a local Ray instance starts on this machine, bound to 127.0.0.1, with the
dashboard and usage reporting off. With ``address`` (``ray start --head`` on a head node, then
``--ray-address HEAD:6379``) the tasks run on the cluster; every node needs this package
installed and the YCB models at ``$YCB_GRASP_MODELS`` (render-dataset also needs ``--out`` on
storage every node sees).
"""

from __future__ import annotations

import os
import multiprocessing as mp
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import argparse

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
    p.add_argument("--backend", choices=BACKENDS, default="local",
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


def check_backend(backend: str, workers: int, address: str | None) -> None:
    """Raise ValueError on an unknown backend, ``workers < 1`` or an address without ``backend="ray"``."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if address and backend != "ray":
        raise ValueError("a Ray address needs backend='ray' (--backend ray)")


def map_workers(factory: Callable[..., Any], init_args: tuple, method: str, items: Sequence[tuple], *,
                backend: str = "local", workers: int = 1, address: str | None = None) -> Iterator[Any]:
    """``worker.<method>(*item)`` for every item, in completion order, on ``workers`` workers built by
    ``factory(*init_args, threads=T)`` (T: the worker's share of the CPU threads; None in this process).

    Raises:
        ValueError: see :func:`check_backend`.
    """
    check_backend(backend, workers, address)
    if not items:
        return
    workers = min(workers, len(items))
    if backend == "ray":
        yield from _map_on_actors(address, workers, factory, init_args, method, items)
    elif workers == 1:
        worker = factory(*init_args, threads=None)
        try:
            yield from (getattr(worker, method)(*item) for item in items)
        finally:
            getattr(worker, "close", lambda: None)()
    else:
        yield from _map_on_processes(workers, factory, init_args, method, items)


# ---------------------------------------------------------------------- local processes
_WORKER: Any = None
_START_ERROR: Exception | None = None


def _init_process(factory: Callable[..., Any], init_args: tuple, threads: int) -> None:
    """Build the process's worker; a failure is kept for :func:`_call_in_process` to raise (a Pool whose
    initializer raises respawns the worker forever instead of failing)."""
    global _WORKER, _START_ERROR
    try:
        _WORKER = factory(*init_args, threads=threads)
    except Exception as err:  # e.g. an estimator argument out of range, a bad camera size
        _START_ERROR = err


def _call_in_process(call: tuple[str, tuple]) -> Any:
    if _START_ERROR is not None:
        raise _START_ERROR  # sent to the parent, which stops the pool and re-raises it
    method, item = call
    return getattr(_WORKER, method)(*item)


def _map_on_processes(workers: int, factory: Callable[..., Any], init_args: tuple, method: str,
                      items: Sequence[tuple]) -> Iterator[Any]:
    threads = max(1, (os.cpu_count() or 1) // workers)
    pool = mp.get_context("spawn").Pool(workers, initializer=_init_process, initargs=(factory, init_args, threads))
    try:
        yield from pool.imap_unordered(_call_in_process, [(method, item) for item in items])
    except BaseException:  # interrupted, failed, or the caller stopped iterating: stop the workers now
        pool.terminate()
        raise
    else:
        pool.close()
    finally:
        pool.join()


# ---------------------------------------------------------------------- Ray actors
class _Actor:
    """A Ray actor holding one worker (one CPU: the worker gets one thread)."""

    def __init__(self, factory: Callable[..., Any], init_args: tuple) -> None:
        self.worker = factory(*init_args, threads=1)

    def call(self, method: str, item: tuple) -> Any:
        return getattr(self.worker, method)(*item)


def _map_on_actors(address: str | None, workers: int, factory: Callable[..., Any], init_args: tuple, method: str,
                   items: Sequence[tuple]) -> Iterator[Any]:
    """Results on ``workers`` actors that are restarted (and their task retried) when their process dies."""
    with ray_session(address, num_cpus=None if address else max(workers, 1)) as ray:
        from ray.util import ActorPool

        actor = ray.remote(num_cpus=1, max_restarts=MAX_RETRIES, max_task_retries=MAX_RETRIES)(_Actor)
        actors = [actor.remote(factory, init_args) for _ in range(workers)]
        try:
            yield from ActorPool(actors).map_unordered(lambda a, item: a.call.remote(method, item), list(items))
        finally:
            for a in actors:
                ray.kill(a)
