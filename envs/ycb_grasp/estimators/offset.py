"""``offset``: ground truth with one fixed, deterministic error on the target's pose.

The error is one signed ``magnitude`` along or about one ``axis``:

* ``x``, ``y``, ``z``: a translation of ``magnitude`` metres along that axis of the TABLE frame
  (the world frame: x, y on the table, z up; the env's ``T_world_cam`` maps camera -> world), so
  ``t_est = t_true + R_cam_world @ (magnitude * e_axis)``, ``R_est = R_true``;
* ``rx``, ``ry``, ``rz``: a rotation of ``magnitude`` degrees about that axis of the OBJECT's own
  model frame (bbox-centred, :class:`ycb_grasp.sim.objects.ObjectModel`), about the model origin:
  ``R_est = R_true @ Rot(axis, magnitude)``, ``t_est = t_true``.

Only the episode's target gets the error; every other spawned object is returned exactly (as by
``oracle``), so the obstacles the policy avoids are where they are. Nothing is drawn at random:
``magnitude=0`` is the oracle. These are the errors a tolerance map measures
(:mod:`ycb_grasp.tools.tolerance`), and the convention of a closed-loop record's ``err_t_table``
(estimate minus truth of the model origin, table frame, m) and ``err_r_obj`` (rotation vector of
``R_true^T @ R_est``, object frame, rad): an ``offset`` estimate has ``err_t_table =
magnitude * e_axis`` or ``err_r_obj = radians(magnitude) * e_axis``. Under a view
(:meth:`~ycb_grasp.estimators.base.PoseEstimator.view`, e.g. the wrist camera) the poses are in that
camera's frame and the same table-frame error is applied through its rotation.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ycb_grasp.estimators.base import Estimate, GroundTruthEstimator, check_inputs
from ycb_grasp.plugins import Option, kwargs_with_defaults

TRANSLATION_AXES = ("x", "y", "z")  # table frame, metres
ROTATION_AXES = ("rx", "ry", "rz")  # object frame, degrees
AXES = TRANSLATION_AXES + ROTATION_AXES
MAX_TRANSLATION_M = 0.5  # an error beyond half a metre is a unit slip (10 mm = 0.01)
MAX_ROTATION_DEG = 180.0


def check_error(axis: str, magnitude: float) -> tuple[str, float]:
    """``(axis, float(magnitude))`` when valid; ValueError naming the unit otherwise."""
    if axis not in AXES:
        raise ValueError(f"axis must be one of {list(AXES)} (x, y, z: table frame; rx, ry, rz: object frame), got {axis!r}")
    try:
        value = float(magnitude)
    except (TypeError, ValueError):
        raise ValueError(f"magnitude must be a number, got {magnitude!r}") from None
    if axis in TRANSLATION_AXES and not (np.isfinite(value) and abs(value) <= MAX_TRANSLATION_M):
        raise ValueError(f"a translation magnitude is in metres, within +-{MAX_TRANSLATION_M} (10 mm = 0.01), got {magnitude}")
    if axis in ROTATION_AXES and not (np.isfinite(value) and abs(value) <= MAX_ROTATION_DEG):
        raise ValueError(f"a rotation magnitude is in degrees, within +-{MAX_ROTATION_DEG:g}, got {magnitude}")
    return axis, value


def apply_error(R: np.ndarray, t: np.ndarray, R_cam_world: np.ndarray, axis: str,
                magnitude: float) -> tuple[np.ndarray, np.ndarray]:
    """The pose ``(R, t)`` (model -> camera, (3, 3) and (3,) m) with the error of the module docstring.

    ``R_cam_world`` (3, 3) rotates table-frame vectors into the camera frame.
    """
    axis, value = check_error(axis, magnitude)
    if axis in TRANSLATION_AXES:
        d_world = np.zeros(3)
        d_world[TRANSLATION_AXES.index(axis)] = value
        return np.array(R, dtype=np.float64), np.asarray(t, dtype=np.float64) + R_cam_world @ d_world
    rotvec = np.zeros(3)
    rotvec[ROTATION_AXES.index(axis)] = np.deg2rad(value)
    return np.asarray(R, dtype=np.float64) @ Rotation.from_rotvec(rotvec).as_matrix(), np.array(t, dtype=np.float64)


def error_label(axis: str, magnitude: float) -> str:
    """``x_10mm``, ``rz_-20deg``: an error in millimetres or degrees."""
    axis, value = check_error(axis, magnitude)
    return f"{axis}_{value * 1000:g}mm" if axis in TRANSLATION_AXES else f"{axis}_{value:g}deg"


class OffsetEstimator(GroundTruthEstimator):
    """The target's exact pose moved by one error (module docstring); the other objects exact.

    Args:
        axis: ``x``, ``y``, ``z`` (translation, table frame) or ``rx``, ``ry``, ``rz`` (rotation, object frame).
        magnitude: signed error, metres for a translation (within +-0.5), degrees for a rotation
            (within +-180).
    """

    name = "offset"

    cli_options = (
        Option("--offset-axis", "axis", "error axis: x, y, z (table frame) or rx, ry, rz (object frame)", str, "AXIS"),
        Option("--offset-magnitude", "magnitude", "signed error of the target, metres (x, y, z) or degrees (rx, ry, rz)",
               float, "V"),
    )
    sweep_argument = "magnitude"

    @classmethod
    def run_kwargs(cls, kwargs: dict) -> dict:
        """Both settings, defaults filled in: the label and ``run.json`` name them."""
        return kwargs_with_defaults(cls, kwargs)

    @classmethod
    def run_label(cls, kwargs: dict) -> str:
        """``offset_x_10mm``, ``offset_rz_-20deg``."""
        return "offset_" + error_label(kwargs["axis"], kwargs["magnitude"])

    def __init__(self, axis: str = "x", magnitude: float = 0.0) -> None:
        super().__init__()
        self.axis, self.magnitude = check_error(axis, magnitude)

    def set_error(self, axis: str, magnitude: float) -> None:
        """Change the error from the next estimate on (a tolerance map reuses one env for every error)."""
        self.axis, self.magnitude = check_error(axis, magnitude)

    def estimate(self, rgb: np.ndarray, K: np.ndarray) -> list[Estimate]:
        check_inputs(rgb, K)
        truth = self.ground_truth()
        env = self._env
        target = getattr(env, "target_obj_id", None)
        if target is None:
            raise RuntimeError("the 'offset' estimator moves the episode's target: the bound env must name it "
                               "(target_obj_id), as YCBGraspEnv does")
        R_cam_world = self.T_world_cam()[:3, :3].T  # the view's camera (default: the env's fixed one)
        out = []
        for e in truth:
            if e.obj_id == target:
                R, t = apply_error(e.R, e.t, R_cam_world, self.axis, self.magnitude)
                e = Estimate(e.obj_id, 1.0, R, t)
            out.append(e)
        return out
