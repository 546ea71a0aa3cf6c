"""Render-and-compare refinement: move an estimate until a rendering of it matches the camera image.

A model-based refiner in the spirit of DeepIM and CosyPose's, without a learned comparison: it renders
what the robot believes, the table under the scene's *nominal* lights, the camera at the calibrated
``T_world_cam`` with the image's intrinsics ``K`` and every estimated object at its estimate, and
compares that with the camera image over the refined object's box. Any camera's image is refined: the
fixed camera's, or the wrist camera's at a look (the estimator's
:meth:`~ycb_grasp.estimators.base.PoseEstimator.view`). The gripper is not drawn: it is not in the
fixed camera's image at reset, and in a wrist look the open fingers cover under 1 % of the image, at its
top and bottom edges (:mod:`ycb_grasp.sim.wrist_camera`), where the clipped cost bounds what they add. Only a :data:`WINDOW`-pixel square around that box is rendered (a camera with
the window's intrinsics; a larger box at a lower resolution), since the rendering's cost grows with its
pixels. The comparison is robust rather than exact: both images are blurred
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
before it looks; never the objects' state. Its cost: a few dozen window renderings (Mesa on the CPU) per
refined image. The other objects do not move while one is refined, so they are drawn once, with their depth
buffer, and each candidate pose is drawn alone and composited in where it is nearer: the same image as
drawing them all (tested), for the cost of drawing one object, which in a pile of 6-10 objects is most of
what a rendering costs.
In the simulator its images and the camera's come from the same renderer, so its gain there overstates what
it would give on real images.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import mujoco
import numpy as np

from ycb_grasp.estimators.base import Estimate, check_inputs
from ycb_grasp.estimators.support_plane import lowest_point_height, refine_on_plane
from ycb_grasp.sim.camera import mj_camera_pose, project, set_camera_intrinsics
from ycb_grasp.sim.render import OffscreenRenderer
from ycb_grasp.sim.scene import GROUP_HIDDEN, GROUP_VISUAL

BLUR_SIGMA = 1.5  # px: Gaussian blur of both images before they are compared
#: px: how far the blur reaches (the radius of OpenCV's kernel for float images, round(4 sigma))
BLUR_REACH = int(round(4 * BLUR_SIGMA))
PIXEL_CLIP = 80.0  # grey levels (0..765 over R + G + B): the most one pixel's difference costs
#: (degrees, metres) per level of the coordinate descent, coarse to fine
STEPS: tuple[tuple[float, float], ...] = ((6.0, 0.006), (3.0, 0.003), (1.5, 0.0015))
MAX_SWEEPS = 6  # sweeps over the degrees of freedom per level, at most
BOX_PAD = 8  # px around the estimate's projected hull: the compared box
#: px: the side of the square window rendered around the box; a box larger than it is compared at a lower
#: resolution (rendering cost grows with the pixels drawn, so small windows are what make it fast)
WINDOW = 160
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


@dataclass(frozen=True)
class Window:
    """A square view of the image around a box, at ``scale`` window pixels per image pixel: window pixel
    (i, j) (column, row; centres at integers) sees image point ``(x0 + (i + 0.5) / scale - 0.5, y0 + ...)``.

    Attributes:
        x0, y0: image pixel seen by the window's top-left corner (see above), pixels.
        scale: window pixels per image pixel, in (0, 1].
        size: the window's side, pixels.
        box: (rows, columns) of the compared box, window pixels.
    """

    x0: float
    y0: float
    scale: float
    size: int
    box: tuple[slice, slice]

    @classmethod
    def around(cls, box: tuple[slice, slice], size: int) -> Window:
        """The window of side ``size`` centred on ``box`` (image pixels), shrunk to fit it when it is larger."""
        rows, cols = box
        h, w = rows.stop - rows.start, cols.stop - cols.start
        scale = min(1.0, size / max(h, w))
        span = size / scale  # image pixels the window covers
        x0 = cols.start + w / 2 - span / 2
        y0 = rows.start + h / 2 - span / 2
        if scale == 1.0:  # whole pixels: the window is an exact crop of the image
            x0, y0 = float(np.floor(x0)), float(np.floor(y0))

        def inside(lo: int, hi: int, origin: float) -> slice:
            a = int(np.ceil((lo - origin + 0.5) * scale - 0.5))
            b = int(np.floor((hi - 1 - origin + 0.5) * scale - 0.5)) + 1
            return slice(max(a, 0), min(b, size))

        return cls(x0, y0, scale, size, (inside(rows.start, rows.stop, y0), inside(cols.start, cols.stop, x0)))

    def intrinsics(self, K: np.ndarray) -> np.ndarray:
        """(3, 3) K of the window from the image's ``K``."""
        s = self.scale
        return np.array([[K[0, 0] * s, 0.0, (K[0, 2] - self.x0 + 0.5) * s - 0.5],
                         [0.0, K[1, 1] * s, (K[1, 2] - self.y0 + 0.5) * s - 0.5], [0.0, 0.0, 1.0]])

    def sample(self, img: np.ndarray) -> np.ndarray:
        """(size, size, 3) float32 window of an (H, W, 3) image, bilinear (exact at scale 1); outside it, 0."""
        s = self.scale
        A = np.array([[1 / s, 0.0, self.x0 + 0.5 / s - 0.5], [0.0, 1 / s, self.y0 + 0.5 / s - 0.5]])
        return cv2.warpAffine(img.astype(np.float32), A, (self.size, self.size),
                              flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_CONSTANT)


def _rotation(axis: np.ndarray, degrees: float) -> np.ndarray:
    """(3, 3) rotation by ``degrees`` about the unit ``axis``."""
    R = np.zeros(9)
    q = np.zeros(4)
    mujoco.mju_axisAngle2Quat(q, axis, np.deg2rad(degrees))
    mujoco.mju_quat2Mat(R, q)
    return R.reshape(3, 3)


class RenderCompareRefiner:
    """Refines estimates of one env's camera images (see the module docstring).

    Args:
        model: a compiled scene of :func:`ycb_grasp.sim.scene.build_model`, owned by the refiner (its
            geom groups, camera and object placements are changed at every rendering).
        index: its :class:`~ycb_grasp.sim.scene.SceneIndex`.
        object_ids: the obj_id of each of the model's objects (``index.obj_body`` order).
        camera_size: (W, H) of the fixed camera's images, pixels: the size :meth:`render` draws whole.
        K: (3, 3) intrinsics of those images, for :meth:`render`; :meth:`refine` takes each image's own.
    """

    def __init__(self, model: mujoco.MjModel, index, object_ids: Sequence[int], camera_size: tuple[int, int],
                 K: np.ndarray) -> None:
        self.model, self.index = model, index
        self.data = mujoco.MjData(model)
        self.slot = {int(obj_id): i for i, obj_id in enumerate(object_ids)}
        self.camera_size = tuple(int(v) for v in camera_size)
        self.K = np.asarray(K, dtype=np.float64)
        self.renderer = OffscreenRenderer(self.camera_size)
        self.window_renderer = OffscreenRenderer((WINDOW, WINDOW))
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

    def render(self, estimates: Sequence[Estimate], T_world_cam: np.ndarray, window: Window | None = None,
               K: np.ndarray | None = None) -> np.ndarray:
        """(H, W, 3) uint8: the scene with ``estimates`` (camera frame; the first of each obj_id) drawn at
        their poses and no other object, seen from ``T_world_cam`` ((4, 4) camera -> world, metres) through
        the fixed camera's lens; with ``window``, (size, size, 3): that window of an image of intrinsics ``K``
        (None: the fixed camera's)."""
        self._place(estimates, T_world_cam, window, K)
        return (self.renderer if window is None else self.window_renderer).rgb(self.model, self.data,
                                                                                 self.index.camera)

    def _window_layer(self, estimates: Sequence[Estimate], T_world_cam: np.ndarray, window: Window,
                      K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`render` of a window, with the rendering's (size, size) depth buffer (larger is nearer)."""
        self._place(estimates, T_world_cam, window, K)
        return self.window_renderer.rgb_and_depth_buffer(self.model, self.data, self.index.camera)

    def _drawn_over(self, backdrop: tuple[np.ndarray, np.ndarray], pose: Estimate, T_world_cam: np.ndarray,
                    window: Window, K: np.ndarray,
                    region: tuple[slice, slice] = (slice(None), slice(None))) -> np.ndarray:
        """(size, size, 3) uint8, or the (rows, columns) ``region`` of it: ``pose`` drawn alone and composited into
        ``backdrop`` (a :meth:`_window_layer` of the other objects) where it is nearer: the window :meth:`render`
        of all of them (up to depth ties), for the cost of drawing one object (a refinement draws the pile once and
        the candidates alone)."""
        rgb, depth = self._window_layer([pose], T_world_cam, window, K)
        return np.where((depth[region] > backdrop[1][region])[..., None], rgb[region], backdrop[0][region])

    def _place(self, estimates: Sequence[Estimate], T_world_cam: np.ndarray, window: Window | None,
               K: np.ndarray | None) -> None:
        """Show ``estimates`` at their poses (and hide every other object), the camera at ``T_world_cam`` with
        the lens of :meth:`render`."""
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
        c = idx.camera
        m.cam_pos[c], m.cam_quat[c] = mj_camera_pose(T_world_cam)
        if window is None:
            set_camera_intrinsics(m, c, self.K, self.camera_size)
        else:
            set_camera_intrinsics(m, c, window.intrinsics(self.K if K is None else K), (window.size, window.size))
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)

    def refine(self, rgb: np.ndarray, K: np.ndarray, estimates: Sequence[Estimate], target: Estimate,
               hull: np.ndarray, T_world_cam: np.ndarray,
               plane: tuple[float, float] | None = None) -> Refinement:
        """Refine ``target`` (one of ``estimates``, all in the camera frame of ``rgb``).

        Args:
            rgb: (H, W, 3) uint8 image of a camera of the scene (the fixed one, the wrist camera).
            K: (3, 3) its intrinsics, pixels.
            estimates: every estimate of the image (the others are drawn where they overlap the box).
            target: the estimate to refine.
            hull: (V, 3) the target model's convex-hull vertices, model frame, metres.
            T_world_cam: (4, 4) camera -> world of the image, metres.
            plane: (table height, largest gap), metres, to keep candidates on the table
                (:func:`~ycb_grasp.estimators.support_plane.refine_on_plane`); None: no plane.
        """
        K = self._check_image(rgb, K)
        box = self._box(hull, target, K, rgb.shape[1::-1])
        others = [e for e in estimates if e.obj_id != target.obj_id and self._overlaps(e, box, K)]
        window = Window.around(box, WINDOW)
        observed = window.sample(cv2.GaussianBlur(rgb.astype(np.float32), (0, 0), BLUR_SIGMA / window.scale))
        observed = observed[window.box]
        backdrop = self._window_layer(others, T_world_cam, window, K)  # the others stay put: drawn once
        # composited and blurred: the box and the blur kernel's reach around it, as far as the window goes (the
        # box's pixels are those of the whole window blurred)
        rows, cols = window.box
        reach = BLUR_REACH
        region = (slice(max(rows.start - reach, 0), rows.stop + reach),
                  slice(max(cols.start - reach, 0), cols.stop + reach))
        inner = (slice(rows.start - region[0].start, rows.stop - region[0].start),
                 slice(cols.start - region[1].start, cols.stop - region[1].start))

        def rendering(pose: Estimate) -> np.ndarray:
            return self._blurred(self._drawn_over(backdrop, pose, T_world_cam, window, K, region))[inner]

        first = rendering(target)
        gain = np.clip(observed.reshape(-1, 3).mean(0) / np.maximum(first.reshape(-1, 3).mean(0), 1.0), *GAIN_RANGE)

        def cost_of(rendered: np.ndarray) -> float:
            return float(np.minimum(np.abs(rendered * gain - observed).sum(-1), PIXEL_CLIP).mean())

        def cost(R: np.ndarray, t: np.ndarray) -> float:
            return cost_of(rendering(Estimate(target.obj_id, target.score, R, t)))

        R, t = target.R, target.t
        on_plane = plane is not None and abs(lowest_point_height(R, t, hull, T_world_cam) - plane[0]) < 1e-6

        def placed(R: np.ndarray, t: np.ndarray) -> np.ndarray:
            """``t`` put back onto the table for rotation ``R`` when the estimate stands on it."""
            return refine_on_plane(R, t, hull, T_world_cam, plane[0], max_gap=plane[1]) if on_plane else t

        before = best = cost_of(first)
        renders = 2  # the backdrop and the first pose
        axes = np.eye(3)
        for degrees, metres in STEPS:
            for _ in range(MAX_SWEEPS):
                improved = False
                for k in range(5 if on_plane else 6):
                    for sign in (-1.0, 1.0):
                        if k < 3:
                            R2 = _rotation(axes[k], sign * degrees) @ R
                            t2 = placed(R2, t)
                        else:
                            R2, t2 = R, placed(R, t + sign * metres * axes[k - 3])
                        c = cost(R2, t2)
                        renders += 1
                        if c < best - 1e-6:
                            best, R, t, improved = c, R2, t2, True
                            break
                if not improved:
                    break
        return Refinement(Estimate(target.obj_id, target.score, R, t), before, best, renders)

    @staticmethod
    def _check_image(rgb: np.ndarray, K: np.ndarray) -> np.ndarray:
        """``K`` as float64 (3, 3), after :func:`~ycb_grasp.estimators.base.check_inputs` and a check that its
        principal point lies inside ``rgb``."""
        check_inputs(rgb, K)
        K = np.asarray(K, dtype=np.float64)
        h, w = rgb.shape[:2]
        if not (0 <= K[0, 2] < w and 0 <= K[1, 2] < h):
            raise ValueError(f"K {K.tolist()} is not the intrinsics of a {w}x{h} image (its principal point lies "
                             "outside it): pass the K of the image given, or refine=False")
        return K

    @staticmethod
    def _box(hull: np.ndarray, e: Estimate, K: np.ndarray, wh: tuple[int, int]) -> tuple[slice, slice]:
        """(rows, columns) of the compared box: the projected hull of ``e``, padded, inside the (W, H) = ``wh`` image."""
        w, h = wh
        uv = project(K, hull @ e.R.T + e.t)
        x0, y0 = np.clip(np.floor(uv.min(0)) - BOX_PAD, 0, [w - 1, h - 1]).astype(int)
        x1, y1 = np.clip(np.ceil(uv.max(0)) + BOX_PAD, [x0 + 1, y0 + 1], [w, h]).astype(int)
        return slice(y0, y1), slice(x0, x1)

    @staticmethod
    def _overlaps(e: Estimate, box: tuple[slice, slice], K: np.ndarray) -> bool:
        """Whether the projected centre of ``e`` comes within its own size of the box (it may occlude it)."""
        if e.t[2] <= 0:
            return False
        u, v = project(K, e.t[None])[0]
        reach = 0.15 * K[0, 0] / e.t[2]  # px: a 0.15 m radius around the centre, the largest YCB half-size
        rows, cols = box
        return cols.start - reach <= u <= cols.stop + reach and rows.start - reach <= v <= rows.stop + reach

    @staticmethod
    def _blurred(img: np.ndarray) -> np.ndarray:
        """``img`` as float32, blurred by :data:`BLUR_SIGMA` pixels."""
        return cv2.GaussianBlur(img.astype(np.float32), (0, 0), BLUR_SIGMA)

    def close(self) -> None:
        self.renderer.close()
        self.window_renderer.close()
