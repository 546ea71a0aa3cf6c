"""Lazily created off-screen renderer (RGB, depth and segmentation) for one model.

The GL context is created on first use, in the process that renders, so an env can be built
in one process and used in another (``gymnasium.vector.AsyncVectorEnv``); EGL/OSMesa contexts
cannot be pickled. ``close()`` frees the context; a later render creates a new one.

Fork safety: a process forked from one that has opened a GL context cannot open one itself
(Mesa's driver state and threads do not survive ``fork``; the child hangs, measured). A render
in such a child therefore raises ``RuntimeError`` naming the fix, start workers with
``"spawn"``, instead of hanging; contexts inherited through the fork are dropped unfreed in the
child (freeing them there would hang too).
"""

from __future__ import annotations

import os
import weakref

import mujoco
import numpy as np

_GL_PID: int | None = None  # process that opened a GL context (None: none yet in this process tree)
_FORKED_AFTER_GL = False  # this process was forked from one with a GL context
_LIVE: "weakref.WeakSet[OffscreenRenderer]" = weakref.WeakSet()
_INHERITED: list = []  # contexts inherited through fork: kept alive so that they are never freed here

FORK_MESSAGE = ("this process was forked from one that had already opened a MuJoCo GL context, and Mesa cannot "
                "open one after fork (it hangs). Start worker processes with the 'spawn' method: "
                "gymnasium.vector.AsyncVectorEnv(fns, context='spawn'), stable_baselines3 "
                "SubprocVecEnv(fns, start_method='spawn'), multiprocessing.get_context('spawn'); or create the "
                "workers before the parent renders")


def _after_fork_in_child() -> None:
    global _FORKED_AFTER_GL
    if _GL_PID is not None:
        _FORKED_AFTER_GL = True
        for r in list(_LIVE):
            if r._renderer is not None:
                _INHERITED.append(r._renderer)
                r._renderer, r._model = None, None


os.register_at_fork(after_in_child=_after_fork_in_child)


class OffscreenRenderer:
    """Renders the camera of a model at a fixed (W, H); one GL context, created on demand."""

    def __init__(self, wh: tuple[int, int]) -> None:
        self.wh = wh  # (W, H) pixels
        self._renderer: mujoco.Renderer | None = None
        self._model: mujoco.MjModel | None = None
        _LIVE.add(self)

    @property
    def is_open(self) -> bool:
        return self._renderer is not None

    def _get(self, model: mujoco.MjModel) -> mujoco.Renderer:
        if self._renderer is not None and self._model is not model:
            self.close()
        if self._renderer is None:
            global _GL_PID
            if _FORKED_AFTER_GL:
                raise RuntimeError(FORK_MESSAGE)
            w, h = self.wh
            self._renderer = mujoco.Renderer(model, height=h, width=w)
            self._model = model
            _GL_PID = os.getpid()
        return self._renderer

    def rgb(self, model: mujoco.MjModel, data: mujoco.MjData, camera: int) -> np.ndarray:
        """(H, W, 3) uint8 image, row 0 at the top."""
        r = self._get(model)
        r.disable_segmentation_rendering()
        r.update_scene(data, camera)
        return r.render().copy()

    def rgb_and_depth_buffer(self, model: mujoco.MjModel, data: mujoco.MjData,
                             camera: int) -> tuple[np.ndarray, np.ndarray]:
        """One rendering's (H, W, 3) uint8 image and its (H, W) float32 depth-buffer values (window depth in
        [0, 1], **larger is nearer**: MuJoCo renders with a reversed depth range; not metres, see :meth:`depth`),
        row 0 at the top: what compositing two renderings by depth needs, for the cost of one. ``mujoco.Renderer`` has no public call that reads both
        buffers of one rendering, so this calls ``mjr_render`` and ``mjr_readPixels`` on its context."""
        r = self._get(model)
        r.disable_segmentation_rendering()
        r.disable_depth_rendering()
        r.update_scene(data, camera)
        w, h = self.wh
        rgb = np.empty((h, w, 3), dtype=np.uint8)
        depth = np.empty((h, w), dtype=np.float32)
        if r._gl_context:
            r._gl_context.make_current()
        mujoco.mjr_render(r._rect, r.scene, r._mjr_context)
        mujoco.mjr_readPixels(rgb, depth, r._rect, r._mjr_context)
        if r._gl_context:  # EGL and OSMesa read bottom row first, as mujoco.Renderer.render flips
            rgb, depth = rgb[::-1], depth[::-1]
        return np.ascontiguousarray(rgb), np.ascontiguousarray(depth)

    def segmentation(self, model: mujoco.MjModel, data: mujoco.MjData, camera: int) -> np.ndarray:
        """(H, W) int32 geom id seen at each pixel, -1 where no geom is."""
        r = self._get(model)
        r.enable_segmentation_rendering()
        r.update_scene(data, camera)
        seg = r.render()
        r.disable_segmentation_rendering()
        geom = np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1)
        return geom.astype(np.int32)

    def depth(self, model: mujoco.MjModel, data: mujoco.MjData, camera: int) -> np.ndarray:
        """(H, W) float32 depth along the optical axis (camera z), metres."""
        r = self._get(model)
        r.enable_depth_rendering()
        r.update_scene(data, camera)
        depth = r.render().astype(np.float32)
        r.disable_depth_rendering()
        return depth

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
        self._renderer = None
        self._model = None
