"""How DataLoader workers start: never by a plain ``fork`` of the training process.

A forked child inherits the parent's thread pools without their threads. OpenCV's pool is the
one that bites: once the parent has run a parallel OpenCV call (a resize, a colour conversion),
a forked worker that touches the pool, ``cv2.setNumThreads`` included, waits forever on a lock
held by a thread that does not exist in the child. OpenMP and oneDNN pools carry the same risk.
Workers therefore start from ``forkserver`` where the platform has it (a clean server process,
forked before any pool exists) and ``spawn`` elsewhere (the default on macOS and Windows).
"""

from __future__ import annotations

import multiprocessing


def worker_context(workers: int) -> str | None:
    """The ``multiprocessing_context`` for a DataLoader with ``workers`` workers (None without workers)."""
    if workers <= 0:
        return None
    return "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
