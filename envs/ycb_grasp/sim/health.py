"""Physics health checks: detect a blown-up simulation before it reaches an observation.

A step is declared broken (the env then truncates with ``info["physics_error"]``) when:

* qpos, qvel or qacc hold NaN or inf;
* MuJoCo raised a warning since the last check (bad qpos/qvel/qacc, which also makes MuJoCo
  silently reset the state; constraint or contact buffer full; bad control);
* an active object moves faster than ``max_speed`` (m/s) or spins faster than
  ``max_spin`` (rad/s), or is farther than ``max_distance`` (metres) from the table centre.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ycb_grasp.sim.spawn import max_speeds

WATCHED_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_CNSTRFULL,
    mujoco.mjtWarning.mjWARN_CONTACTFULL,
    mujoco.mjtWarning.mjWARN_BADCTRL,
)


class HealthMonitor:
    """Remembers MuJoCo's warning counters and checks the state against the limits above."""

    def __init__(self, max_speed: float = 20.0, max_spin: float = 300.0, max_distance: float = 2.0) -> None:
        self.max_speed, self.max_spin, self.max_distance = max_speed, max_spin, max_distance
        self._counts = np.zeros(len(WATCHED_WARNINGS), dtype=np.int64)

    def reset(self, data: mujoco.MjData) -> None:
        """Take the current warning counters as the baseline."""
        self._counts = self._read(data)

    @staticmethod
    def _read(data: mujoco.MjData) -> np.ndarray:
        return np.array([data.warning[int(w)].number for w in WATCHED_WARNINGS], dtype=np.int64)

    def check(self, data: mujoco.MjData, obj_qpos: np.ndarray, obj_qvel: np.ndarray) -> str | None:
        """Return a description of what is wrong, or None if the state is sane.

        Args:
            obj_qpos, obj_qvel: qpos/qvel addresses of the active objects' free joints.
        """
        for name in ("qpos", "qvel", "qacc"):
            arr = getattr(data, name)
            if not np.all(np.isfinite(arr)):
                return f"non-finite values in {name} at t={data.time:.3f} s"
        counts = self._read(data)
        new = counts > self._counts
        self._counts = counts
        if new.any():
            names = [mujoco.mjtWarning(int(w)).name for w, n in zip(WATCHED_WARNINGS, new) if n]
            return f"MuJoCo warning(s) {', '.join(names)} at t={data.time:.3f} s (simulation unstable)"
        speed, spin = max_speeds(data, obj_qvel)
        if speed > self.max_speed:
            return f"an object moves at {speed:.1f} m/s (> {self.max_speed} m/s) at t={data.time:.3f} s"
        if spin > self.max_spin:
            return f"an object spins at {spin:.0f} rad/s (> {self.max_spin} rad/s) at t={data.time:.3f} s"
        if len(obj_qpos):
            dist = np.linalg.norm(data.qpos[obj_qpos[:, None] + np.arange(3)], axis=1).max()
            if dist > self.max_distance:
                return f"an object is {dist:.2f} m from the table centre (> {self.max_distance} m)"
        return None
