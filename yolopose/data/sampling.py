"""Deterministic, resumable, sharded order of training draws.

Training is iteration-based: iteration ``i`` consumes the global batch of draws
``p = i * world_size * batch_size + j`` for ``j`` in ``[0, world_size * batch_size)``; rank ``r``
takes the ``batch_size`` consecutive draws starting at ``(i * world_size + r) * batch_size``.
Draw ``p`` belongs to epoch ``e = p // n`` (``n`` samples) and picks sample
``perm(seed, e)[p % n]``, where ``perm`` is a seeded permutation per epoch. Each draw also gets
its own augmentation seed derived from ``(seed, p)``.

The order is therefore a pure function of (seed, iteration, batch size, world size): a run
resumed at iteration ``i`` sees exactly the draws the uninterrupted run would have seen, no
matter how many DataLoader workers compute them.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from torch.utils.data import Sampler


def draw_seed(seed: int, position: int) -> int:
    """Augmentation seed (uint32) of draw ``position`` of a run seeded ``seed``."""
    return int(np.random.SeedSequence([seed, position]).generate_state(1)[0])


class DrawSampler(Sampler):
    """Infinite sampler yielding ``(sample_index, augmentation_seed)`` for one rank.

    Feed it to a ``DataLoader`` with ``batch_size=batch_size``: every batch is then one
    iteration of this rank, starting at ``start_iteration``.
    """

    def __init__(self, num_samples: int, batch_size: int, seed: int, start_iteration: int = 0,
                 rank: int = 0, world_size: int = 1) -> None:
        if num_samples < 1:
            raise ValueError("the training set is empty: check --data (no images with visible objects found)")
        if batch_size < 1:
            raise ValueError(f"batch size must be >= 1, got {batch_size}")
        if not 0 <= rank < world_size:
            raise ValueError(f"rank {rank} is outside a world of size {world_size}")
        if start_iteration < 0:
            raise ValueError(f"start iteration must be >= 0, got {start_iteration}")
        self.num_samples, self.batch_size, self.seed = num_samples, batch_size, seed
        self.start_iteration, self.rank, self.world_size = start_iteration, rank, world_size

    def _permutation(self, epoch: int) -> np.ndarray:
        return np.random.default_rng([self.seed, epoch]).permutation(self.num_samples)

    def positions(self, iteration: int) -> range:
        """Global draw positions this rank consumes at ``iteration``."""
        first = (iteration * self.world_size + self.rank) * self.batch_size
        return range(first, first + self.batch_size)

    def __iter__(self) -> Iterator[tuple[int, int]]:
        epoch, perm = -1, None
        iteration = self.start_iteration
        while True:
            for p in self.positions(iteration):
                if p // self.num_samples != epoch:
                    epoch = p // self.num_samples
                    perm = self._permutation(epoch)
                yield int(perm[p % self.num_samples]), draw_seed(self.seed, p)
            iteration += 1
