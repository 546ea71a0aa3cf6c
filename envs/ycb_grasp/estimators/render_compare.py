"""Render-and-compare refinement: move an estimate until a rendering of it matches the camera image.

A model-based refiner in the spirit of DeepIM and CosyPose's, without a learned comparison: it renders
what the robot believes, the table under the scene's *nominal* lights, the camera at the calibrated
``T_world_cam`` and every estimated object at its estimate (the gripper is not drawn: refine images
it is not in, such as the fixed camera's at reset), and compares that with the camera image over the
refined object's box. The comparison is robust rather than exact: both images are blurred
(:data:`BLUR_SIGMA` px), the rendering's channels are scaled to the image's means in the box (light
brighter or dimmer than the nominal one, white balance), and each pixel's absolute difference, summed
over R, G and B, is clipped at :data:`PIXEL_CLIP` grey levels, so pixels of objects the estimator
missed cost no more than a wrong pose.

The search is coordinate descent from the estimate: rotations about the camera's x, y and z axes
through the object's origin and moves along the image's x and y, in steps of :data:`STEPS`
(degrees, metres) until no step lowers the cost. With the support plane, every candidate is put back
onto the table along its viewing ray (:func:`~ycb_grasp.estimators.support_plane.refine_on_plane`), so
the search moves in the pose's five free degrees; an estimate off the table also moves in depth.

What it reads from the env, once, at :meth:`RenderCompareRefiner.from_env`: the compiled scene (the
object meshes and textures, the table, the lights and the camera as built), i.e. what a robot knows
before it looks; never the objects' state. Its cost: ~25 ms per rendering on the CPU (Mesa), ~85
renderings per refined estimate. In the simulator its images and the camera's come from the same
renderer, so its gain there overstates what it would give on real images.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import mujoco
import numpy as np

from ycb_grasp.estimators.base import Estimate
from ycb_grasp.estimators.support_plane import lowest_point_height, refine_on_plane
from ycb_grasp.sim.camera import mj_camera_pose, project
from ycb_grasp.sim.render import OffscreenRenderer
from ycb_grasp.sim.scene import GROUP_HIDDEN, GROUP_VISUAL

BLUR_SIGMA = 1.5  # px: Gaussian blur of both images before they are compared
PIXEL_CLIP = 80.0  # grey levels (0..765 over R + G + B): the most one pixel's difference costs
#: (degrees, metres) per level of the coordinate descent, coarse to fine
STEPS: tuple[tuple[float, float], ...] = ((6.0, 0.006), (3.0, 0.003))
MAX_SWEEPS = 6  # sweeps over the degrees of freedom per level, at most
BOX_PAD = 8  # px around the estimate's projected hull: the compared box
GAIN_RANGE = (0.25, 4.0)  # the per-channel brightness factors allowed


@dataclass(frozen=True)
class Refinement:
    """What one refinement did.

    Attributes:
        estimate: the refined estimate (same obj_id and score).
        cost_before, cost_after: the comparison's cost (mean clipped grey-level difference) of the
            estimate given and of the refined one.
        renders: renderings made.
    """

    estimate: Estimate
    cost_before: float
    cost_after: float
    renders: int


def _rotation(axis: np.ndarray, degrees: float) -> np.ndarray:
    """(3, 3) rotation by ``degrees`` about the unit ``axis``."""
    R = np.zeros(9)
    q = np.zeros(4)
    mujoco.mju_axisAngle2Quat(q, axis, np.deg2rad(degrees))
    mujoco.mju_quat2Mat(R, q)
    return R.reshape(3, 3)


class RenderCompareRefiner:
    """Refines estimates of the images of one env's fixed camera (see the module docstring).

    Args:
        model: a compiled scene of :func:`ycb_grasp.sim.scene.build_model`, owned by the refiner (its
            geom groups, camera and object placements are changed at every rendering).
        index: its :class:`~ycb_grasp.sim.scene.SceneIndex`.
        object_ids: the obj_id of each of the model's objects (``index.obj_body`` order).
        camera_size: (W, H) of the fixed camera's images, pixels.
        K: (3, 3) intrinsics of those images: images of another K are refused.
    """

    def __init__(self, model: mujoco.MjModel, index, object_ids: Sequence[int], camera_size: tuple[int, int],
                 K: np.ndarray) -> None:
        self.model, self.index = model, index
        self.data = mujoco.MjData(model)
        self.slot = {int(obj_id): i for i, obj_id in enumerate(object_ids)}
        self.camera_size = tuple(int(v) for v in camera_size)
        self.K = np.asarray(K, dtype=np.float64)
        self.renderer = OffscreenRenderer(self.camera_size)
        # nothing is simulated here: island sleeping would keep resting bodies and the camera where they were
        model.opt.enableflags &= ~int(mujoco.mjtEnableBit.mjENBL_SLEEP)
        model.geom_group[index.gripper_geoms] = GROUP_HIDDEN
        for geoms in index.obj_visual_geoms:
            model.geom_group[geoms] = GROUP_HIDDEN

    @classmethod
    def from_env(cls, env) -> RenderCompareRefiner:
        """A refiner of ``env``'s fixed camera: a copy of its compiled scene with the nominal look
        (:class:`~ycb_grasp.sim.randomization.SceneLook`), whatever the current episode's lights."""
        world = env.unwrapped.world
        model = copy.deepcopy(world.model)
        world.look.restore(model)
        return cls(model, world.index, [m.obj_id for m in world.object_models], world.camera_size, world.K)

    def render(self, estimates: Sequence[Estimate], T_world_cam: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8: the scene with ``estimates`` (camera frame; the first of each obj_id) drawn at
        their poses and no other object, seen from ``T_world_cam`` ((4, 4) camera -> world, metres)."""
        m, d, idx = self.model, self.data, self.index
        for geoms in idx.obj_visual_geoms:
            m.geom_group[geoms] = GROUP_HIDDEN
        drawn = set()
        for e in estimates:
            i = self.slot.get(e.obj_id)
            if i is None or e.obj_id in drawn:
                continue
            drawn.add(e.obj_id)
            T = T_world_cam[:3, :3] @ e.R
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, T.reshape(-1))
            a = idx.obj_qpos[i]
            d.qpos[a:a + 3] = T_world_cam[:3, :3] @ e.t + T_world_cam[:3, 3]
            d.qpos[a + 3:a + 7] = quat
            m.geom_group[idx.obj_visual_geoms[i]] = GROUP_VISUAL
        m.cam_pos[idx.camera], m.cam_quat[idx.camera] = mj_camera_pose(T_world_cam)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)
        return self.renderer.rgb(m, d, idx.camera)

    def refine(self, rgb: np.ndarray, K: np.ndarray, estimates: Sequence[Estimate], target: Estimate,
               hull: np.ndarray, T_world_cam: np.ndarray,
               plane: tuple[float, float] | None = None) -> Refinement:
        """Refine ``target`` (one of ``estimates``, all in the camera frame of ``rgb``).

        Args:
            rgb: (H, W, 3) uint8 image of the fixed camera.
            K: (3, 3) its intrinsics (must be the env camera's).
            estimates: every estimate of the image (the others are drawn where they overlap the box).
            target: the estimate to refine.
            hull: (V, 3) the target model's convex-hull vertices, model frame, metres.
            T_world_cam: (4, 4) camera -> world of the image, metres.
            plane: (table height, largest gap), metres, to keep candidates on the table
                (:func:`~ycb_grasp.estimators.support_plane.refine_on_plane`); None: no plane.
        """
        self._check_image(rgb, K)
        others = [e for e in estimates if e is not target]
        box = self._box(hull, target)
        others = [e for e in others if e.obj_id != target.obj_id and self._overlaps(e, box)]
        observed = self._prepared(rgb, box)
        first = self._prepared(self.render(others + [target], T_world_cam), box)
        gain = np.clip(observed.reshape(-1, 3).mean(0) / np.maximum(first.reshape(-1, 3).mean(0), 1.0), *GAIN_RANGE)

        def cost_of(rendered: np.ndarray) -> float:
            return float(np.minimum(np.abs(rendered * gain - observed).sum(-1), PIXEL_CLIP).mean())

        def cost(R: np.ndarray, t: np.ndarray) -> float:
            pose = Estimate(target.obj_id, target.score, R, t)
            return cost_of(self._prepared(self.render(others + [pose], T_world_cam), box))

        def placed(R: np.ndarray, t: np.ndarray) -> np.ndarray:
            if plane is None:
                return t
            return refine_on_plane(R, t, hull, T_world_cam, plane[0], max_gap=plane[1])

        R, t = target.R, target.t
        before = best = cost_of(first)
        renders = 1
        on_plane = plane is not None and abs(lowest_point_height(R, t, hull, T_world_cam) - plane[0]) < 1e-6
        axes = np.eye(3)
        for degrees, metres in STEPS:
            for _ in range(MAX_SWEEPS):
                improved = False
                for k in range(5 if on_plane else 6):
                    for sign in (-1.0, 1.0):
                        if k < 3:
                            R2 = _rotation(axes[k], sign * degrees) @ R
                            t2 = placed(R2, t) if on_plane else t
                        else:
                            R2, t2 = R, t + sign * metres * axes[k - 3]
                            t2 = placed(R2, t2) if on_plane else t2
                        c = cost(R2, t2)
                        renders += 1
                        if c < best - 1e-6:
                            best, R, t, improved = c, R2, t2, True
                            break
                if not improved:
                    break
        return Refinement(Estimate(target.obj_id, target.score, R, t), before, best, renders)

    def _check_image(self, rgb: np.ndarray, K: np.ndarray) -> None:
        w, h = self.camera_size
        if np.shape(rgb)[:2] != (h, w) or not np.allclose(K, self.K, atol=1e-6):
            raise ValueError(f"render-and-compare refines images of the env's fixed camera ({w}x{h}, its K); got an "
                             f"image of shape {np.shape(rgb)} and K {np.asarray(K).tolist()}. Refine only that "
                             "camera's images, or pass refine=False")

    def _box(self, hull: np.ndarray, e: Estimate) -> tuple[slice, slice]:
        """(rows, columns) of the compared box: the projected hull of ``e``, padded, inside the image."""
        w, h = self.camera_size
        uv = project(self.K, hull @ e.R.T + e.t)
        x0, y0 = np.clip(np.floor(uv.min(0)) - BOX_PAD, 0, [w - 1, h - 1]).astype(int)
        x1, y1 = np.clip(np.ceil(uv.max(0)) + BOX_PAD, [x0 + 1, y0 + 1], [w, h]).astype(int)
        return slice(y0, y1), slice(x0, x1)

    def _overlaps(self, e: Estimate, box: tuple[slice, slice]) -> bool:
        """Whether the projected centre of ``e`` comes within its own size of the box (it may occlude it)."""
        if e.t[2] <= 0:
            return False
        u, v = project(self.K, e.t[None])[0]
        reach = 0.15 * self.K[0, 0] / e.t[2]  # px: a 0.15 m radius around the centre, the largest YCB half-size
        rows, cols = box
        return cols.start - reach <= u <= cols.stop + reach and rows.start - reach <= v <= rows.stop + reach

    @staticmethod
    def _prepared(img: np.ndarray, box: tuple[slice, slice]) -> np.ndarray:
        """(h, w, 3) float32 crop of ``img`` to ``box``, blurred (as the whole image would be, up to its border)."""
        pad = int(np.ceil(4 * BLUR_SIGMA))
        rows, cols = box
        r0, c0 = max(rows.start - pad, 0), max(cols.start - pad, 0)
        crop = img[r0:rows.stop + pad, c0:cols.stop + pad].astype(np.float32)
        blurred = cv2.GaussianBlur(crop, (0, 0), BLUR_SIGMA)
        return blurred[rows.start - r0:rows.stop - r0, cols.start - c0:cols.stop - c0]

    def close(self) -> None:
        self.renderer.close()
