"""``DIR/recipe.json``: what a recipe folder has done, how long each step took, and its plan.

The recipe clock is the sum of the seconds its steps ran, across reruns: a step's time is added
when it finishes. A training chunk's time is its run's training seconds (each checkpoint records
them, :func:`yolopose.engine.run_state.train_seconds`), so a process interrupted mid-chunk keeps
its time up to its last checkpoint on the clock, as it keeps its work; the time after that
checkpoint is lost with the iterations it ran. A render, which resumes from the images it wrote,
keeps its seconds under ``running`` every :data:`HEARTBEAT_S` while it runs (and exactly when it
fails), and its rerun adds to them, so a process killed mid-render loses at most one heartbeat.
Other interrupted steps (an evaluation, the probe) count their successful rerun. A
``clock_corrections`` list (``step``, ``added_s``, ``why``) records
seconds added to a step by hand, e.g. for a run begun before chunks counted their training
seconds; the model card lists it. It counts every step that builds the release file, rendering the training, ``dev``
and ``val`` images included; rendering and scoring the test splits come after it and are timed on
their own (:data:`TEST_STEPS`), as a time-to-accuracy benchmark stops its clock at the model.
Writes are atomic (temporary file + rename).
"""

from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path

from yolopose.recipe.protocol import TESTS

STATE_FILE = "recipe.json"
#: Seconds between the writes of a heartbeat step's running time (``StepTimer(..., heartbeat_s=...)``).
HEARTBEAT_S = 30.0
#: The steps that score the release file (outside the recipe clock): rendering and evaluating each test split.
TEST_STEPS = frozenset(f"{step}_{name}" for name in TESTS for step in ("render", "test"))


class RecipeState:
    """The recipe folder's record: ``steps`` (name -> seconds, once done), ``plan``, ``curve``, settings."""

    def __init__(self, folder: Path, data: dict) -> None:
        self.folder, self.data = Path(folder), data
        self._lock = threading.RLock()  # a heartbeat thread writes and saves too

    @classmethod
    def open(cls, folder: Path, settings: dict) -> "RecipeState":
        """Load ``folder/recipe.json`` or start one; a folder begun with other settings is refused."""
        path = Path(folder) / STATE_FILE
        if path.is_file():
            data = json.loads(path.read_text())
            if data["settings"] != settings:
                changed = sorted(k for k in settings if data["settings"].get(k) != settings[k])
                raise ValueError(f"{folder} holds a recipe begun with other settings ({', '.join(changed)} differ); "
                                 "rerun it with the same --config and --minutes, or give a new --out")
            return cls(folder, data)
        return cls(folder, {"settings": settings, "steps": {}, "plan": None, "curve": []})

    @property
    def elapsed_s(self) -> float:
        """The recipe clock: seconds of the steps done that build the release file."""
        return float(sum(v for k, v in self.data["steps"].items() if k not in TEST_STEPS))

    @property
    def test_s(self) -> float:
        """Seconds of the test steps done (rendering and scoring the test splits)."""
        return float(sum(v for k, v in self.data["steps"].items() if k in TEST_STEPS))

    def done(self, step: str) -> bool:
        return step in self.data["steps"]

    def finish(self, step: str, seconds: float) -> None:
        with self._lock:
            self.data["steps"][step] = round(seconds, 3)
            self.data.get("running", {}).pop(step, None)
            self.save()

    def running_s(self, step: str) -> float:
        """Seconds an unfinished step has run so far in earlier processes (0 when none were kept)."""
        return float(self.data.get("running", {}).get(step, 0.0))

    def keep_running(self, step: str, seconds: float) -> None:
        """Record an unfinished step's seconds so far (a heartbeat, or the step failing)."""
        with self._lock:
            self.data.setdefault("running", {})[step] = round(seconds, 3)
            self.save()

    def save(self) -> None:
        with self._lock:
            self.folder.mkdir(parents=True, exist_ok=True)
            tmp = self.folder / f".{STATE_FILE}.{os.getpid()}"  # the lock keeps one writer per process
            tmp.write_text(json.dumps(self.data, indent=1))
            os.replace(tmp, self.folder / STATE_FILE)


class StepTimer:
    """``with StepTimer(state, name):`` runs a step once and adds its seconds to the clock.

    With ``heartbeat_s`` the step's seconds so far are saved every ``heartbeat_s`` and when it fails,
    and a rerun starts from them (for a step that resumes its own work; the step must not change
    ``state.data`` while it runs, since the heartbeat thread saves it).
    """

    def __init__(self, state: RecipeState, name: str, heartbeat_s: float | None = None) -> None:
        self.state, self.name, self.heartbeat_s = state, name, heartbeat_s

    def seconds(self) -> float:
        return self.before + time.monotonic() - self.start

    def __enter__(self) -> "StepTimer":
        self.before = self.state.running_s(self.name) if self.heartbeat_s else 0.0
        self.start, self._stop = time.monotonic(), threading.Event()
        if self.heartbeat_s:
            self._beat = threading.Thread(target=self._heartbeat, name=f"heartbeat {self.name}", daemon=True)
            self._beat.start()
        return self

    def _heartbeat(self) -> None:
        while not self._stop.wait(self.heartbeat_s):
            self.state.keep_running(self.name, self.seconds())

    def __exit__(self, exc_type, exc, tb) -> None:
        self._stop.set()
        if self.heartbeat_s:
            self._beat.join()
        if exc_type is None:
            self.state.finish(self.name, self.seconds())
        elif self.heartbeat_s:
            self.state.keep_running(self.name, self.seconds())
