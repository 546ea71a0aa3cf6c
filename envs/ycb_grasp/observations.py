"""Observations of ``YCBGrasp-v0``: the space of each ``obs_mode`` and the observation dicts.

The env builds its ``observation_space`` in ``__init__`` with
:func:`observation_space` and every observation with :func:`observe`; the keys of each mode are
listed in :mod:`ycb_grasp.env`. In short, every mode has ``proprio`` and ``target_obj_id``;
``"state"`` adds ``num_slots`` object slots of ground truth (:data:`DEFAULT_SLOTS`, more
for scenes of more objects), ``"rgb"`` the camera image (and the wrist camera's, ``wrist_image``,
when the env has one) and
``"pose"`` slots of a pose estimator's output (:func:`select_slots`), with ``obj_score``.

Frames and units: ``obj_rot`` is R_cam_obj (model -> OpenCV camera frame) row-major and
``obj_pos`` t_cam_obj in metres, clipped to the space ([-1, 1] and [-3, 3]); ``proprio`` is
:data:`PROPRIO_FIELDS`: the TCP position in the table frame (m), yaw (rad), jaw opening (m) and
is_grasped (0/1), clipped to the workspace grown by a margin. Images are (H, W, 3) uint8, row 0
at the top. Slots are sorted by obj_id and padded with zeros (obj_id 0 = empty).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from gymnasium import spaces

from ycb_grasp.choices import OBS_MODES
from ycb_grasp.sim.robot import MAX_OPENING
from ycb_grasp.sim.scene import Workspace

if TYPE_CHECKING:
    from ycb_grasp.estimators.base import Estimate

#: Object slots of the ``state`` and ``pose`` observations unless a scene holds more objects.
DEFAULT_SLOTS = 5
PROPRIO_FIELDS = ("tcp_x", "tcp_y", "tcp_z", "yaw", "opening", "is_grasped")


# ---------------------------------------------------------------- spaces


def observation_space(obs_mode: str, workspace: Workspace, camera_wh: tuple[int, int],
                      flat_slots: bool = False, num_slots: int = DEFAULT_SLOTS,
                      wrist_wh: tuple[int, int] | None = None) -> spaces.Dict:
    """The space of ``obs_mode``: the common keys plus the mode's own.

    Args:
        camera_wh: (W, H) of the camera image, pixels.
        flat_slots: ``obj_rot`` (S * 9,) and ``obj_pos`` (S * 3,) instead of (S, 9) and (S, 3).
        num_slots: S, the object slots.
        wrist_wh: (W, H) of the wrist camera image: ``"rgb"`` then has ``wrist_image`` too; None = no
            wrist camera (other modes ignore it).
    """
    S = num_slots
    if obs_mode not in OBS_MODES:
        raise ValueError(f"obs_mode={obs_mode!r} is not supported; use one of {list(OBS_MODES)}")
    ws = workspace
    lo = np.array([ws.tcp_x[0] - 0.05, ws.tcp_y[0] - 0.05, ws.tcp_z[0] - 0.05, ws.yaw[0] - 0.5, -0.01, 0.0])
    hi = np.array([ws.tcp_x[1] + 0.05, ws.tcp_y[1] + 0.05, ws.tcp_z[1] + 0.05, ws.yaw[1] + 0.5, MAX_OPENING + 0.01, 1.0])
    common = {"proprio": spaces.Box(lo.astype(np.float32), hi.astype(np.float32), dtype=np.float32),
              "target_obj_id": spaces.Discrete(22)}
    if obs_mode == "rgb":
        w, h = camera_wh
        own = {"image": spaces.Box(0, 255, (h, w, 3), np.uint8)}
        if wrist_wh is not None:
            own["wrist_image"] = spaces.Box(0, 255, (wrist_wh[1], wrist_wh[0], 3), np.uint8)
    else:
        def slot_shape(width: int) -> tuple[int, ...]:
            return (S * width,) if flat_slots else (S, width)

        own = {
            "obj_ids": spaces.Box(0, 21, (S,), np.int64),
            "obj_mask": spaces.MultiBinary(S),
            "obj_rot": spaces.Box(-1.0, 1.0, slot_shape(9), np.float32),
            "obj_pos": spaces.Box(-3.0, 3.0, slot_shape(3), np.float32),
            "target_slot": spaces.Discrete(S),
        }
        if obs_mode == "pose":
            own["obj_score"] = spaces.Box(0.0, 1.0, (S,), np.float32)
            own["target_slot"] = spaces.Discrete(S + 1)  # S = target not detected
    return spaces.Dict({**common, **own})


# ---------------------------------------------------------------- observations


def observe(env: Any) -> dict[str, Any]:
    """The observation of a :class:`~ycb_grasp.env.YCBGraspEnv` in its current state: the common keys
    plus its ``obs_mode``'s own; every value lies in its space."""
    st = env.gripper_state()
    proprio = np.array([*st.pos, st.yaw, st.opening, float(env.is_grasped())], dtype=np.float64)
    box = env.observation_space["proprio"]
    obs = {"proprio": np.clip(proprio, box.low, box.high).astype(np.float32),
           "target_obj_id": int(env.object_models[env.target_index].obj_id)}
    if env.obs_mode == "state":
        entries = [(env.object_models[i].obj_id, *_rt(env.object_pose_cam(i))) for i in env.active]
        obs.update(_slots(entries, env.num_slots), target_slot=int(np.nonzero(env.active == env.target_index)[0][0]))
    elif env.obs_mode == "rgb":
        obs["image"] = env.render_camera()
        if "wrist_image" in env.observation_space.spaces:
            obs["wrist_image"] = env.render_wrist()
    else:
        estimates = env.pose_estimates
        obs.update(_slots([(e.obj_id, e.R, e.t) for e in estimates], env.num_slots, [e.score for e in estimates]),
                   target_slot=next((slot for slot, e in enumerate(estimates) if e is env.target_estimate),
                                    env.num_slots))
    if env.flat_slots and "obj_rot" in obs:
        obs["obj_rot"], obs["obj_pos"] = obs["obj_rot"].reshape(-1), obs["obj_pos"].reshape(-1)
    return obs


def _rt(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return T[:3, :3], T[:3, 3]


def _slots(entries: Sequence[tuple[int, np.ndarray, np.ndarray]], num_slots: int,
           scores: Sequence[float] | None = None) -> dict[str, np.ndarray]:
    """``obj_ids``, ``obj_mask`` (, ``obj_score``), ``obj_rot``, ``obj_pos`` of up to ``num_slots``
    (obj_id, R (3, 3), t (3,) m) entries, with their ``scores`` when given."""
    ids = np.zeros(num_slots, np.int64)
    mask = np.zeros(num_slots, np.int8)
    rot = np.zeros((num_slots, 9), np.float32)
    pos = np.zeros((num_slots, 3), np.float32)
    for slot, (obj_id, R, t) in enumerate(entries):
        ids[slot], mask[slot] = obj_id, 1
        rot[slot] = np.clip(np.asarray(R).reshape(9), -1.0, 1.0)
        pos[slot] = np.clip(t, -3.0, 3.0)
    out = {"obj_ids": ids, "obj_mask": mask}
    if scores is not None:
        out["obj_score"] = np.zeros(num_slots, np.float32)
        out["obj_score"][:len(scores)] = scores
    return {**out, "obj_rot": rot, "obj_pos": pos}


# ---------------------------------------------------------------- obs_mode="pose": an estimator's output


def select_slots(estimates: Iterable[Any], max_slots: int = DEFAULT_SLOTS) -> list[Estimate]:
    """The best-scoring estimate per obj_id, the ``max_slots`` best of those, sorted by obj_id.

    ``estimates`` are what an estimator returned: :class:`~ycb_grasp.estimators.base.Estimate` or
    anything with ``obj_id``, ``score``, ``R``, ``t`` (:func:`~ycb_grasp.estimators.base.as_estimate`).
    """
    from ycb_grasp.estimators.base import as_estimate

    if isinstance(estimates, (str, bytes)) or not isinstance(estimates, Iterable):
        raise TypeError(f"an estimator must return a list of estimates, got {type(estimates).__name__}")
    best: dict[int, Estimate] = {}
    for e in map(as_estimate, estimates):
        if e.obj_id not in best or e.score > best[e.obj_id].score:
            best[e.obj_id] = e
    kept = sorted(best.values(), key=lambda e: (-e.score, e.obj_id))[:max_slots]
    return sorted(kept, key=lambda e: e.obj_id)


def pose_errors(points: np.ndarray, R_gt: np.ndarray, t_gt: np.ndarray,
                estimate: Estimate | None) -> tuple[float, float]:
    """(ADD, ADD-S) in metres of an estimate against the ground truth; (inf, inf) when it is None (missed).

    ``points`` (P, 3) are model-frame surface points in metres; poses map model -> camera.
    """
    if estimate is None:
        return math.inf, math.inf
    from yolopose.geometry.metrics import add, add_s  # numpy/scipy only (no torch)

    return add(points, R_gt, t_gt, estimate.R, estimate.t), add_s(points, R_gt, t_gt, estimate.R, estimate.t)
