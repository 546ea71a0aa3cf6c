"""MP4 replays of evaluation episodes, with the estimated and the true pose drawn over the camera image.

:class:`ReplayRecorder` watches one episode of a ``YCBGrasp-v0`` env through
:attr:`World.step_hooks <ycb_grasp.sim.world.World.step_hooks>` and streams an H.264 (yuv420p,
``+faststart``, so browsers play it) MP4 through the ffmpeg that ``imageio-ffmpeg`` ships:

1. :meth:`~ReplayRecorder.start` (right after ``env.reset``) takes the camera image the estimator saw
   and holds it for ``hold_s`` seconds, captioned "estimator input";
2. while the episode runs, a frame is rendered every ``every_s`` simulated seconds (checked after each
   ``World.simulate`` call: once per 0.1 s ee_delta step, every 20 ms in a grasp primitive), and each
   frame is shown for ``1 / fps`` s of video (default 0.1 s every 0.1 s at 10 fps: real time);
3. :meth:`~ReplayRecorder.finish` renders the final state, holds it for ``hold_s`` with the outcome
   of the episode's record (success or failure kind, ADD / ADD-S), removes the hook and moves the
   finished file to its path (until then it is ``<name>.partial.mp4`` beside it).

Every frame shows, in the OpenCV camera frame of the env's ``K`` and image:

* the target's true pose in green (:data:`TRUTH_RGB`) and its estimate in magenta
  (:data:`ESTIMATE_RGB`), each as the projected outline of the model (the silhouette of a decimated
  mesh, :data:`OUTLINE_FACES` triangles) plus the model's x/y/z axes, 2 px at 640x480;
* the other estimates thinner (1 px) in orange (:data:`OTHER_RGB`), with their names;
* a legend (top left) and a caption (bottom).

Recording costs one camera render per frame (about 27 ms at 640x480 on llvmpipe) plus about 1 ms of
drawing per outline; ``scale`` shrinks what is written, not what is rendered.

Videos of a run go to :func:`video_path` (``<run_dir>/videos/episode_<index:04d>.mp4``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import trimesh

#: Overlay colours, RGB (the frames are RGB).
TRUTH_RGB = (0, 230, 0)
ESTIMATE_RGB = (255, 0, 255)
OTHER_RGB = (255, 150, 0)
#: Triangles of the decimated mesh whose projection gives an outline (about 1 ms per outline).
OUTLINE_FACES = 600
#: Axis length as a fraction of the model's largest bounding-box side.
AXIS_FRACTION = 0.6
#: Fixed-point bits of the outline and axis coordinates handed to OpenCV (sub-pixel drawing).
SHIFT = 3
#: x264 settings: constant quality 23 (its default), fast preset, one thread (evaluation workers
#: share the cores).
X264_PARAMS = ("-preset", "veryfast", "-crf", "23", "-threads", "1", "-movflags", "+faststart")

_OUTLINE_MESHES: dict[str, tuple[np.ndarray, np.ndarray]] = {}


def video_path(run_dir: str | os.PathLike, episode_index: int) -> Path:
    """Where the replay of episode ``episode_index`` of the run in ``run_dir`` goes:
    ``<run_dir>/videos/episode_<index:04d>.mp4``."""
    index = int(episode_index)
    if index < 0:
        raise ValueError(f"episode_index must be >= 0, got {episode_index}")
    return Path(run_dir) / "videos" / f"episode_{index:04d}.mp4"


# ---------------------------------------------------------------------------- geometry and drawing


def scaled_intrinsics(K: np.ndarray, sx: float, sy: float) -> np.ndarray:
    """(3, 3) intrinsics of an image resized by (sx, sy) from one with ``K`` (pixel centres kept)."""
    S = np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])
    return S @ np.asarray(K, dtype=np.float64)


def project(points_cam: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(N, 2) pixel coordinates (u right, v down) of (N, 3) camera-frame points (OpenCV frame, m);
    NaN for points not in front of the camera (z <= 1 mm)."""
    p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
    uvw = p @ np.asarray(K, dtype=np.float64).T
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = uvw[:, :2] / uvw[:, 2:3]
    uv[p[:, 2] <= 1e-3] = np.nan
    return uv


def outline_mesh(model: Any) -> tuple[np.ndarray, np.ndarray]:
    """(V, 3) vertices (model frame, m) and (F, 3) faces of ``model``'s mesh decimated to about
    :data:`OUTLINE_FACES` triangles; computed once per mesh file and process."""
    key = str(getattr(model, "mesh_path", id(model)))
    if key not in _OUTLINE_MESHES:
        vertices = np.asarray(model.vertices, dtype=np.float64)
        faces = np.asarray(model.faces, dtype=np.int64)
        if len(faces) > OUTLINE_FACES:
            mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
            mesh = mesh.simplify_quadric_decimation(face_count=OUTLINE_FACES)
            vertices, faces = np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)
        _OUTLINE_MESHES[key] = (vertices, faces)
    return _OUTLINE_MESHES[key]


def outline_contours(vertices: np.ndarray, faces: np.ndarray, R: np.ndarray, t: np.ndarray, K: np.ndarray,
                     size_wh: tuple[int, int]) -> list[np.ndarray]:
    """Outer contours of the projected mesh (model -> camera by ``R`` (3, 3), ``t`` (3,) m) in an image of
    ``size_wh`` pixels, as OpenCV int32 contours in fixed point (``SHIFT`` bits); empty when the model
    is behind the camera or outside the image."""
    uv = project(vertices @ np.asarray(R, dtype=np.float64).T + np.asarray(t, dtype=np.float64), K)
    w, h = size_wh
    tri = uv[faces]  # (F, 3, 2)
    tri = tri[np.isfinite(tri).all(axis=(1, 2))]
    if len(tri) == 0:
        return []
    # rasterise on a canvas around the projection (at most one image width/height beyond each side),
    # so outlines running off the image stay closed
    tri = np.clip(tri, [-w, -h], [2 * w, 2 * h])
    lo = np.floor(tri.reshape(-1, 2).min(axis=0)).astype(np.int64) - 1
    hi = np.ceil(tri.reshape(-1, 2).max(axis=0)).astype(np.int64) + 1
    if (hi[0] < 0) or (hi[1] < 0) or (lo[0] >= w) or (lo[1] >= h):
        return []
    mask = np.zeros((int(hi[1] - lo[1]) + 1, int(hi[0] - lo[0]) + 1), np.uint8)
    cv2.fillPoly(mask, list(np.round((tri - lo) * (1 << SHIFT)).astype(np.int32)), 255, lineType=cv2.LINE_8,
                 shift=SHIFT)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    return [((c + lo.astype(np.int32)) * (1 << SHIFT)).astype(np.int32) for c in contours]


def draw_pose(image: np.ndarray, R: np.ndarray, t: np.ndarray, K: np.ndarray, rgb: tuple[int, int, int],
              thickness: int, model: Any | None = None, label: str | None = None,
              contours: list[np.ndarray] | None = None) -> None:
    """Draw one pose (model -> OpenCV camera: ``R`` (3, 3), ``t`` (3,) m) into ``image`` (H, W, 3) RGB
    uint8, in place: the model's projected outline (when ``model`` is given; ``contours``: that
    outline as :func:`outline_contours` gave it, to reuse it), its x/y/z axes (:data:`AXIS_FRACTION`
    of its largest side; 5 cm without a model) and ``label`` at the origin."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64).reshape(3)
    if not (np.isfinite(R).all() and np.isfinite(t).all()):
        return
    h, w = image.shape[:2]
    colour = tuple(int(c) for c in rgb)
    if model is not None:
        vertices, faces = outline_mesh(model)
        if contours is None:
            contours = outline_contours(vertices, faces, R, t, K, (w, h))
        cv2.polylines(image, contours, True, colour, thickness, cv2.LINE_AA, shift=SHIFT)
        length = AXIS_FRACTION * float(np.ptp(vertices, axis=0).max())
    else:
        length = 0.05
    ends = project(np.vstack([t, t + length * R.T]), K)  # origin, then the x, y, z axis tips
    if not np.isfinite(ends).all():
        return
    fixed = np.round(ends * (1 << SHIFT)).astype(np.int64)
    origin = (int(fixed[0, 0]), int(fixed[0, 1]))
    scale = max(h / 480.0, 0.4)
    for axis, name in enumerate("xyz", start=1):
        tip = (int(fixed[axis, 0]), int(fixed[axis, 1]))
        cv2.line(image, origin, tip, colour, thickness, cv2.LINE_AA, shift=SHIFT)
        at = (int(round(ends[axis, 0])) + 2, int(round(ends[axis, 1])) - 2)
        cv2.putText(image, name, at, cv2.FONT_HERSHEY_SIMPLEX, 0.35 * scale, colour, 1, cv2.LINE_AA)
    if label:
        _text(image, label, (int(round(ends[0, 0])) + 4, int(round(ends[0, 1])) + 12), colour, 0.35 * scale)


def _text(image: np.ndarray, text: str, org: tuple[int, int], rgb: tuple[int, int, int], scale: float,
          backing: bool = True) -> None:
    """``text`` at ``org`` (bottom-left, px) in ``rgb``; ``backing`` darkens a box behind it so it
    reads on any background (drawn once: OpenCV's glyph advance depends on the stroke thickness, so
    a thicker outline pass would not line up)."""
    thick = max(1, int(round(scale * 2)))
    if backing:
        (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thick)
        _panel(image, org[0] - 2, org[1] - th - 2, org[0] + tw + 2, org[1] + base + 1)
    cv2.putText(image, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, rgb, thick, cv2.LINE_AA)


def _panel(image: np.ndarray, x0: int, y0: int, x1: int, y1: int) -> None:
    """Darken the box (x0, y0)-(x1, y1) so text on it reads well."""
    h, w = image.shape[:2]
    x0, x1, y0, y1 = max(0, x0), min(w, x1), max(0, y0), min(h, y1)
    if x1 > x0 and y1 > y0:
        image[y0:y1, x0:x1] = (image[y0:y1, x0:x1].astype(np.uint16) * 2 // 5).astype(np.uint8)


def draw_legend(image: np.ndarray, entries: list[tuple[str, tuple[int, int, int], int]]) -> None:
    """A legend in the top-left corner: one (text, RGB colour, line thickness) per row."""
    h = image.shape[0]
    scale = max(h / 480.0, 0.4)
    row, font = int(round(16 * scale)), 0.4 * scale
    width = int(round(150 * scale))
    _panel(image, 0, 0, width, row * len(entries) + int(6 * scale))
    for i, (text, colour, thickness) in enumerate(entries):
        y = row * (i + 1)
        cv2.line(image, (int(5 * scale), y - int(4 * scale)), (int(25 * scale), y - int(4 * scale)), colour,
                 thickness, cv2.LINE_AA)
        _text(image, text, (int(30 * scale), y), (255, 255, 255), font, backing=False)


def draw_caption(image: np.ndarray, lines: list[str]) -> None:
    """``lines`` of text at the bottom of ``image`` on a dark band."""
    h = image.shape[0]
    scale = max(h / 480.0, 0.4)
    row = int(round(18 * scale))
    _panel(image, 0, h - row * len(lines) - int(6 * scale), image.shape[1], h)
    for i, line in enumerate(lines):
        _text(image, line, (int(6 * scale), h - row * (len(lines) - 1 - i) - int(6 * scale)), (255, 255, 255),
              0.45 * scale, backing=False)


def outcome_lines(record: Mapping[str, Any] | None) -> list[str]:
    """Caption lines of an episode's record (:mod:`ycb_grasp.tools.episodes`): the outcome (``success``,
    ``failure``, ``detail``, ``lift`` m), then the target's pose error (``add``, ``add_s`` m; None =
    not detected). Fields the record lacks are left out; nothing for None."""
    if not record:
        return []
    lines, outcome = [], []
    if record.get("success"):
        outcome.append("SUCCESS")
    elif "success" in record or record.get("failure"):
        failed = f"FAILED: {record.get('failure') or 'not lifted'}"
        if record.get("detail"):
            failed += f" ({str(record['detail'])[:60]})"
        outcome.append(failed)
    if record.get("lift") is not None:
        outcome.append(f"lift {1000.0 * float(record['lift']):.0f} mm")
    if outcome:
        lines.append(" | ".join(outcome))
    if "add" in record:
        add, add_s = record["add"], record.get("add_s")
        if add is None or not math.isfinite(float(add)):
            lines.append("target not detected")
        else:
            error = f"ADD {1000.0 * float(add):.1f} mm"
            if add_s is not None and math.isfinite(float(add_s)):
                error += f" | ADD-S {1000.0 * float(add_s):.1f} mm"
            lines.append(error)
    return lines


# ---------------------------------------------------------------------------- writing


class _H264Writer:
    """Frames (H, W, 3) RGB uint8 into an H.264 yuv420p MP4 through imageio-ffmpeg's ffmpeg."""

    def __init__(self, path: Path, size_wh: tuple[int, int], fps: float) -> None:
        import imageio_ffmpeg

        self.path = path
        self.size_wh = size_wh
        self._gen = imageio_ffmpeg.write_frames(
            str(path), size_wh, pix_fmt_in="rgb24", pix_fmt_out="yuv420p", fps=float(fps), quality=None,
            codec="libx264", macro_block_size=2, ffmpeg_log_level="error",
            output_params=["-f", "mp4", *X264_PARAMS])
        try:
            self._gen.send(None)  # starts ffmpeg
        except Exception as err:
            raise RuntimeError(f"cannot start ffmpeg to write {path}: {err}") from err
        self.frames = 0

    def write(self, frame: np.ndarray, repeat: int = 1) -> None:
        w, h = self.size_wh
        if frame.shape != (h, w, 3) or frame.dtype != np.uint8:
            raise ValueError(f"a frame must be ({h}, {w}, 3) uint8, got {frame.shape} {frame.dtype}")
        data = np.ascontiguousarray(frame)
        try:
            for _ in range(repeat):
                self._gen.send(data)
        except Exception as err:
            raise RuntimeError(f"writing {self.path} failed: {err}") from err
        self.frames += repeat

    def close(self) -> None:
        try:
            self._gen.close()
        except Exception as err:
            raise RuntimeError(f"finishing {self.path} failed: {err}") from err


# ---------------------------------------------------------------------------- recorder


class ReplayRecorder:
    """Record one episode of a ``YCBGrasp-v0`` env as an MP4 with pose overlays (see the module docstring).

    Usage: ``rec = ReplayRecorder(path); obs, info = env.reset(...); rec.start(env)``, run the episode,
    then ``rec.finish(record)`` (or :meth:`abort` on an error; as a context manager it aborts on an
    exception). One recorder records one episode at a time and can be started again after finishing.

    Args:
        path: the ``.mp4`` file to write (its folder is created).
        fps: frames per second of the video (> 0).
        every_s: simulated seconds between rendered frames (> 0); video speed = ``every_s * fps`` x real time.
        hold_s: seconds (of video) the estimator's image at the start and the final frame are shown (>= 0;
            at least one frame each).
        scale: size of the written frames relative to the camera image, in (0, 1] (rounded to even
            pixel counts, as yuv420p needs).

    Raises:
        ValueError: a path that is not ``.mp4`` or is a folder, or a value out of range.
    """

    def __init__(self, path: str | os.PathLike, fps: float = 10.0, every_s: float = 0.1, hold_s: float = 1.0,
                 scale: float = 1.0) -> None:
        self.path = Path(path)
        if self.path.suffix.lower() != ".mp4":
            raise ValueError(f"a replay video must be an .mp4 file, got {str(path)!r}")
        if self.path.is_dir():
            raise ValueError(f"replay video path {str(path)!r} is a folder, not a file")
        for name, value, ok, rule in (("fps", fps, lambda v: v > 0, "> 0"),
                                      ("every_s", every_s, lambda v: v > 0, "> 0"),
                                      ("hold_s", hold_s, lambda v: v >= 0, ">= 0"),
                                      ("scale", scale, lambda v: 0 < v <= 1, "in (0, 1]")):
            try:
                number = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"{name} must be a number {rule}, got {value!r}") from None
            if not (math.isfinite(number) and ok(number)):
                raise ValueError(f"{name} must be a finite number {rule}, got {value!r}")
        self.fps, self.every_s, self.hold_s, self.scale = float(fps), float(every_s), float(hold_s), float(scale)
        self._env: Any = None
        self._world: Any = None
        self._hook: Callable[[Any], None] | None = None
        self._writer: _H264Writer | None = None
        self._K = np.eye(3)
        self._t0 = self._next_t = 0.0
        self._estimate_outlines: dict[bytes, list[np.ndarray]] = {}  # estimates stay put between estimator runs

    # -------------------------------------------------------------- lifetime
    @property
    def recording(self) -> bool:
        """True between :meth:`start` and :meth:`finish` / :meth:`abort`."""
        return self._writer is not None

    @property
    def partial_path(self) -> Path:
        """Where the video is written until :meth:`finish` moves it to :attr:`path`."""
        return self.path.with_name(self.path.stem + ".partial.mp4")

    @property
    def frames(self) -> int:
        """Video frames written so far (held frames counted each time)."""
        return 0 if self._writer is None else self._writer.frames

    def start(self, env: Any) -> None:
        """Begin recording ``env`` (a ``YCBGrasp-v0`` env or its ``unwrapped``), right after its reset:
        writes the current camera image (what the estimator saw) for ``hold_s`` and registers the
        step hook.

        Raises:
            RuntimeError: already recording, the env is closed, or ffmpeg cannot write the file.
            ValueError: ``env`` is not a YCBGrasp env.
        """
        if self.recording:
            raise RuntimeError(f"ReplayRecorder for {self.path} is already recording; finish() it first")
        u = getattr(env, "unwrapped", env)
        world = getattr(u, "world", None)
        if world is None or not hasattr(world, "step_hooks") or not hasattr(u, "object_models"):
            raise ValueError(f"ReplayRecorder records a YCBGrasp-v0 env, got {type(env).__name__}")
        if getattr(u, "_closed", False):
            raise RuntimeError("ReplayRecorder.start: the env is closed")
        rgb = u.render_camera()
        h, w = rgb.shape[:2]
        out_w, out_h = (max(2, 2 * round(w * self.scale / 2)), max(2, 2 * round(h * self.scale / 2)))
        self._K = scaled_intrinsics(u.K, out_w / w, out_h / h)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise RuntimeError(f"cannot create the folder of replay video {self.path}: {err}") from err
        self._env, self._world = u, world
        self._estimate_outlines = {}
        self._writer = _H264Writer(self.partial_path, (out_w, out_h), self.fps)
        try:
            self._t0 = float(world.data.time)
            self._next_t = self._t0 + self.every_s
            self._writer.write(self._frame(rgb, ["estimator input"]), self._held_frames())
        except BaseException:
            self.abort()
            raise
        self._hook = self._on_simulate
        world.step_hooks.append(self._hook)

    def finish(self, record: Mapping[str, Any] | None = None) -> Path:
        """Write the final state held for ``hold_s`` with ``record``'s outcome (an episode record of
        :mod:`ycb_grasp.tools.episodes`, or None), remove the hook, close the file; returns :attr:`path`.

        Raises:
            RuntimeError: not recording, or ffmpeg failed (the partial file is removed).
        """
        if not self.recording:
            raise RuntimeError(f"ReplayRecorder for {self.path} is not recording; call start(env) first")
        self._remove_hook()
        try:
            rgb = self._env.render_camera()
            t = float(self._world.data.time) - self._t0
            self._writer.write(self._frame(rgb, [f"t = {t:.1f} s (end)", *outcome_lines(record)]),
                               self._held_frames())
            self._writer.close()
        except BaseException:
            self.abort()
            raise
        self._writer = None
        self._env = self._world = None
        os.replace(self.partial_path, self.path)
        return self.path

    def abort(self) -> None:
        """Stop recording without a video: remove the hook, stop ffmpeg, delete the partial file.
        Does nothing when not recording."""
        self._remove_hook()
        writer, self._writer = self._writer, None
        self._env = self._world = None
        if writer is not None:
            try:
                writer.close()
            except RuntimeError:
                pass  # the file is deleted anyway
        self.partial_path.unlink(missing_ok=True)

    def __enter__(self) -> ReplayRecorder:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is not None:
            self.abort()

    # -------------------------------------------------------------- frames
    def _held_frames(self) -> int:
        return max(1, round(self.hold_s * self.fps))

    def _remove_hook(self) -> None:
        if self._hook is not None and self._world is not None:
            hooks = self._world.step_hooks
            while self._hook in hooks:
                hooks.remove(self._hook)
        self._hook = None

    def _on_simulate(self, world: Any) -> None:
        """Step hook: a frame for every ``every_s`` of simulated time that passed (one render, repeated)."""
        t = float(world.data.time)
        if t + 1e-9 < self._next_t:
            return
        due = int((t + 1e-9 - self._next_t) // self.every_s) + 1
        self._next_t += due * self.every_s
        self._writer.write(self._frame(world.render_camera(), [f"t = {t - self._t0:.1f} s"]), due)

    def _frame(self, rgb: np.ndarray, caption: list[str]) -> np.ndarray:
        """The camera image ``rgb`` resized to the video's size, the overlays and ``caption`` drawn on it."""
        u = self._env
        w, h = self._writer.size_wh
        frame = np.ascontiguousarray(rgb[..., :3])
        if frame.shape[:2] != (h, w):
            frame = cv2.resize(frame, (w, h), interpolation=cv2.INTER_AREA)
        else:
            frame = frame.copy()
        thick = max(1, int(round(2 * h / 480)))
        models = {int(m.obj_id): m for m in u.object_models}
        target = u.object_models[u.target_index]
        target_id = int(target.obj_id)
        estimates = list(u.pose_estimates)
        for est in estimates:
            if int(est.obj_id) != target_id:
                model = models.get(int(est.obj_id))
                draw_pose(frame, est.R, est.t, self._K, OTHER_RGB, 1, model,
                          label=getattr(model, "name", str(est.obj_id)), contours=self._estimate_outline(est, model))
        T = np.asarray(u.object_pose_cam(u.target_index))
        draw_pose(frame, T[:3, :3], T[:3, 3], self._K, TRUTH_RGB, thick, target)
        target_est = u.target_estimate
        if target_est is not None:
            draw_pose(frame, target_est.R, target_est.t, self._K, ESTIMATE_RGB, thick, target,
                      contours=self._estimate_outline(target_est, target))
        legend = [("true pose (target)", TRUTH_RGB, thick)]
        if target_est is not None:
            legend.append(("estimate (target)", ESTIMATE_RGB, thick))
        elif getattr(u, "estimator", None) is not None:
            legend.append(("estimate: missed", ESTIMATE_RGB, thick))
        if any(int(e.obj_id) != target_id for e in estimates):
            legend.append(("other estimates", OTHER_RGB, 1))
        draw_legend(frame, legend)
        draw_caption(frame, [f"target {target.name} | {caption[0]}", *caption[1:]])
        return frame

    def _estimate_outline(self, est: Any, model: Any | None) -> list[np.ndarray] | None:
        """The outline of estimate ``est`` in the video frame, computed once per pose."""
        if model is None:
            return None
        R, t = np.asarray(est.R, dtype=np.float64), np.asarray(est.t, dtype=np.float64)
        key = int(est.obj_id).to_bytes(2, "little") + R.tobytes() + t.tobytes()
        if key not in self._estimate_outlines:
            vertices, faces = outline_mesh(model)
            self._estimate_outlines[key] = outline_contours(vertices, faces, R, t, self._K, self._writer.size_wh)
        return self._estimate_outlines[key]
