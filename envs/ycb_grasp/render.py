"""Lazily created off-screen renderer (RGB, depth and segmentation) for one model.

The GL context is created on first use, in the process that renders, so an env can be built
in one process and used in another (``gymnasium.vector.AsyncVectorEnv``); EGL/OSMesa contexts
cannot be pickled. ``close()`` frees the context; a later render creates a new one.
"""

from __future__ import annotations

import mujoco
import numpy as np


class OffscreenRenderer:
    """Renders the camera of a model at a fixed (W, H); one GL context, created on demand."""

    def __init__(self, size: tuple[int, int]) -> None:
        self.size = size
        self._renderer: mujoco.Renderer | None = None
        self._model: mujoco.MjModel | None = None

    @property
    def is_open(self) -> bool:
        return self._renderer is not None

    def _get(self, model: mujoco.MjModel) -> mujoco.Renderer:
        if self._renderer is not None and self._model is not model:
            self.close()
        if self._renderer is None:
            w, h = self.size
            self._renderer = mujoco.Renderer(model, height=h, width=w)
            self._model = model
        return self._renderer

    def rgb(self, model: mujoco.MjModel, data: mujoco.MjData, camera: int) -> np.ndarray:
        """(H, W, 3) uint8 image, row 0 at the top."""
        r = self._get(model)
        r.disable_segmentation_rendering()
        r.update_scene(data, camera)
        return r.render().copy()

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
