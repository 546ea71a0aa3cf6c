"""One row per finished training episode, kept by a stable-baselines3 callback.

The PPO examples train on the env's ``info`` dicts (``success`` in grasp mode, ``placed`` and
``picks`` on the clear task); :class:`EpisodeLog` turns every finished episode's ``info`` into a
row with the caller's ``row`` function, logs the mean of one column over the last ``window``
episodes to SB3's logger, samples the 1-minute load average at every rollout's end, optionally
stops learning after ``max_seconds`` of wall-clock, and writes the rows as CSV (at every
rollout's end when ``csv`` is given, so a long run's curve can be read while it trains).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np


class EpisodeLog:
    """Rows ``row(timestep, info)`` of finished training episodes (``columns`` names their fields).

    ``metric`` = (logger key, column name): the mean of that column over the last ``window`` rows
    is recorded at every step once a row exists.
    """

    def __init__(self, columns: Sequence[str], row: Callable[[int, dict[str, Any]], tuple],
                 metric: tuple[str, str], window: int = 100, max_seconds: float | None = None,
                 csv: Path | None = None) -> None:
        if metric[1] not in columns:
            raise ValueError(f"metric column {metric[1]!r} is not one of the columns {list(columns)}")
        self.columns, self.row, self.metric, self.window = tuple(columns), row, metric, window
        self.rows: list[tuple] = []
        self.load: list[float] = []
        self.max_seconds, self.csv, self.stopped_early = max_seconds, csv, False
        self._start = time.perf_counter()

    def column(self, name: str) -> np.ndarray:
        """One column of every row so far, as a float array (shape ``(len(rows),)``)."""
        index = self.columns.index(name)
        return np.array([r[index] for r in self.rows], dtype=float)

    def recent_mean(self, name: str, window: int | None = None) -> float | None:
        """Mean of column ``name`` over the last ``window`` rows (default: the log's); None before any row."""
        if not self.rows:
            return None
        return float(np.mean(self.column(name)[-(window or self.window):]))

    def callback(self):
        """The SB3 ``BaseCallback`` to pass to ``model.learn(callback=...)``; it appends to this log."""
        from stable_baselines3.common.callbacks import BaseCallback

        log = self

        class _EpisodeLogCallback(BaseCallback):
            def _on_step(self) -> bool:
                for done, info in zip(self.locals["dones"], self.locals["infos"]):
                    if done:
                        log.rows.append(tuple(log.row(self.num_timesteps, info)))
                if log.rows:
                    self.logger.record(log.metric[0], log.recent_mean(log.metric[1]))
                if log.max_seconds is not None and time.perf_counter() - log._start > log.max_seconds:
                    log.stopped_early = True
                    return False  # the wall-clock limit: stop learning here
                return True

            def _on_rollout_end(self) -> None:
                log.load.append(os.getloadavg()[0])
                if log.csv is not None:
                    log.write_csv(log.csv)

        return _EpisodeLogCallback()

    def write_csv(self, path: Path) -> None:
        """The rows under a header of the column names."""
        path.write_text(",".join(self.columns) + "\n"
                        + "".join(",".join(str(int(v) if isinstance(v, bool) else v) for v in r) + "\n"
                                  for r in self.rows))
