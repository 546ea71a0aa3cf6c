"""``yolopose`` and ``yolopose-epnp``: a trained YOLOPose network, from the image and K only.

* ``yolopose``: the network's own pose, R from RotEst and t from the translation head (the
  paper's full model);
* ``yolopose-epnp``: R and t from RANSAC EPnP (:func:`yolopose.geometry.pnp.solve_ibb_epnp`) between the
  32 predicted IBB keypoints and the object's interpolated bounding box (the paper's
  "IBB + EPnP" ablation). A detection for which EPnP finds no pose is dropped (a miss).

Several detections may share an obj_id; all are returned, best score first (the env keeps the
best per object).

Support-plane refinement (``support_plane=True``, the default): the robot's calibration, the
camera pose ``T_world_cam`` and the table height, read from the bound env at every estimate
(never the objects' state), moves each estimate that stands on the table along its viewing ray
until the model's lowest point touches the table (:mod:`ycb_grasp.estimators.support_plane`); an
image of another camera (the wrist camera), estimated under
:meth:`~ycb_grasp.estimators.base.PoseEstimator.view`, gets the plane under that camera's pose. The IBB needs each object's bounding-box size, read from the YCB models
(:func:`ycb_grasp.sim.objects.load_model`), the same models the checkpoint is trained on.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from importlib.resources import files
from pathlib import Path

import numpy as np

from ycb_grasp.estimators.base import Estimate, PoseEstimator, check_batch, check_inputs, check_targets
from ycb_grasp.estimators.support_plane import DEFAULT_MAX_GAP, DEFAULT_VIEW_MAX_GAP, refine_on_plane
from ycb_grasp.plugins import Option
from ycb_grasp.sim.camera import invert
from ycb_grasp.sim.objects import ObjectModel, find_model_files, load_model, models_root

#: The shipped checkpoint (``.safetensors`` + ``.json``), package data of ``ycb_grasp.assets``.
DEFAULT_CHECKPOINT = Path(str(files("ycb_grasp.assets"))) / "checkpoints" / "yolopose_cpu.safetensors"


def resolve_checkpoint(path: str | os.PathLike | None) -> Path:
    """The ``.safetensors`` file of a checkpoint file, prefix, folder or training run folder
    (:func:`yolopose.checkpoint_format.resolve_checkpoint`); None: :data:`DEFAULT_CHECKPOINT`."""
    from yolopose.checkpoint_format import resolve_checkpoint as resolve

    try:
        return resolve(path, default=DEFAULT_CHECKPOINT)
    except FileNotFoundError as err:
        raise type(err)(f"{err}; without a checkpoint argument the shipped {DEFAULT_CHECKPOINT.name} is used") from err


class YOLOPoseEstimator(PoseEstimator):
    """``yolopose``: 6D poses from a YOLOPose checkpoint, R from RotEst and t from the head.

    :class:`YOLOPoseEPnPEstimator` (``yolopose-epnp``) takes R and t from EPnP instead.

    Args:
        checkpoint: checkpoint directory, prefix or file (default: the shipped checkpoint).
        score_threshold: keep detections whose class probability exceeds this, in [0, 1); None
            (default) = the checkpoint's calibrated ``metadata["score_threshold"]`` (``yolopose convert
            --score-threshold``), else :data:`yolopose.models.inference.DEFAULT_SCORE_THRESHOLD`.
        device: torch device of the network (``"cpu"``, ``"cuda"``).
        models_root: folder of the YCB models (bounding boxes for ``"epnp"``, vertices for the plane).
        support_plane: refine estimates onto the table plane (needs :meth:`bind` to an env, or
            :meth:`set_support_plane`).
        target_score_threshold: when no detection of the episode's target (the bound env's
            ``target_obj_id``: the object the task asks for, which it says is on the table) exceeds
            ``score_threshold``, keep the query with the highest probability of the target's class instead,
            as the target, when that probability exceeds this lower score (whatever the query's best class);
            the other objects keep ``score_threshold``. None (default): every object alike. Needs
            :meth:`bind` to an env (or :meth:`~ycb_grasp.estimators.base.PoseEstimator.target`, or
            ``targets`` in :meth:`estimate_batch`).
        refine: refine the task's target (as ``target_score_threshold`` finds it) by render-and-compare
            (:mod:`ycb_grasp.estimators.render_compare`; 0.4-0.6 s per image on 2 cores), in the fixed camera's
            images and in those of another camera's :meth:`~ycb_grasp.estimators.base.PoseEstimator.view` (the
            wrist looks), where a :meth:`~ycb_grasp.estimators.base.PoseEstimator.hypotheses` pose of the
            target is refined too and the better match kept; needs :meth:`bind` to an env, whose compiled scene
            it renders.
        max_plane_gap: estimates whose lowest point is farther than this (m) from the table are not moved.
        view_plane_gap: the same for images estimated under :meth:`~ycb_grasp.estimators.base.PoseEstimator.view`
            (another camera: the wrist camera's looks), whose depth errs more.
        runtime: what runs the network: ``auto`` (OpenVINO on the CPU, torch on a GPU), ``torch``
            or ``openvino`` (:mod:`yolopose.engine.runtime`).
        precision: ``auto`` (bf16 where the device runs it natively), ``bf16``, ``fp32``, or ``int8``
            (OpenVINO runtime only: the IR ``yolopose quantize`` wrote beside the checkpoint,
            ``<checkpoint prefix>.int8.xml``; an error names the command when it is missing or
            was quantised from other weights).
        num_threads: OpenVINO's inference threads (None: ``torch.get_num_threads()`` when built);
            torch's come from :func:`torch.set_num_threads`.
    """

    pose = "rotest"  # "rotest" (network R and t) or "epnp" (EPnP on the predicted keypoints)

    def __init__(self, checkpoint: str | os.PathLike | None = None,
                 score_threshold: float | None = None, device: str = "cpu",
                 models_root: str | os.PathLike | None = None, target_score_threshold: float | None = None,
                 support_plane: bool = True, refine: bool = False,
                 max_plane_gap: float = DEFAULT_MAX_GAP, view_plane_gap: float = DEFAULT_VIEW_MAX_GAP,
                 runtime: str = "auto", precision: str = "auto",
                 num_threads: int | None = None) -> None:
        if score_threshold is not None and not 0.0 <= score_threshold < 1.0:
            raise ValueError(f"score_threshold must be in [0, 1), got {score_threshold}")
        from yolopose.engine.checkpoint import load
        from yolopose.engine.runtime import build_runtime, resolve_runtime
        from yolopose.precision import resolve_inference_precision

        self.runtime = resolve_runtime(runtime, device)  # argument errors before the checkpoint is read
        self.precision = resolve_inference_precision(precision, self.runtime, device)
        self.checkpoint = resolve_checkpoint(checkpoint)
        ckpt = load(self.checkpoint, device=device)
        self.model = build_runtime(ckpt.model, self.runtime, self.precision, num_threads, checkpoint=self.checkpoint)
        if score_threshold is None:
            score_threshold = ckpt.score_threshold  # the calibrated one, else yolopose's default
        self.score_threshold, self.models_root = float(score_threshold), models_root
        if target_score_threshold is not None and not 0.0 <= target_score_threshold <= self.score_threshold:
            raise ValueError(f"target_score_threshold must be in [0, score_threshold = {self.score_threshold:g}] (a "
                             f"lower bar for the task's target), got {target_score_threshold}")
        self.target_score_threshold = None if target_score_threshold is None else float(target_score_threshold)
        self.refine = bool(refine)
        self.reads_target = self.target_score_threshold is not None or self.refine
        self.renders_scene = self.compares_hypotheses = self.refine
        self._refiner = None  # the RenderCompareRefiner, built at the first refined image
        self.support_plane, self.max_plane_gap = bool(support_plane), float(max_plane_gap)
        self.view_plane_gap = float(view_plane_gap)
        self._models: dict[int, ObjectModel] = {}
        self._extents: dict[int, np.ndarray] = {}
        self._env = None
        self._plane: tuple[np.ndarray, float] | None = None

    name = "yolopose"

    cli_options = (
        Option("--checkpoint", "checkpoint", "checkpoint file, prefix or training run folder (default: the shipped "
               "checkpoint)", str, "PATH"),
        Option("--score-threshold", "score_threshold", "keep detections with class probability above P (default: the "
               "checkpoint's calibrated threshold)", float, "P"),
        Option("--device", "device", "torch device of the network, cpu or cuda", str, "DEV"),
        Option("--target-score-threshold", "target_score_threshold", "keep the episode's target down to score P when "
               "no detection of it reaches the score threshold (the run is labelled <name>-tthr<P>)", float, "P"),
        Option("--refine", "refine", "refine the target's estimate by render-and-compare against the camera image "
               "(the run is labelled <name>-refine)", const=True),
        Option("--no-support-plane", "support_plane", "do not refine estimates onto the table plane (the run is "
               "labelled <name>-noplane)", const=False),
    )

    @classmethod
    def run_kwargs(cls, kwargs: dict) -> dict:
        """The arguments with the checkpoint resolved to an absolute path (the default one included)."""
        return {**kwargs, "checkpoint": str(resolve_checkpoint(kwargs.get("checkpoint")).resolve())}

    @classmethod
    def run_label(cls, kwargs: dict) -> str:
        """Run name for ``ycb-grasp evaluate``: ``-noplane`` marks runs without support-plane refinement,
        ``-thr<P>`` a score threshold other than the checkpoint's, ``-tthr<P>`` the target's lower bar, ``-refine``
        render-and-compare refinement,
        ``-gap<M>`` / ``-vgap<M>`` support-plane gaps other than the defaults, ``-<runtime>`` / ``-<precision>`` others than ``auto`` (e.g.
        ``yolopose-thr0.15-int8``)."""
        label = cls.name + ("-noplane" if kwargs.get("support_plane") is False else "")
        if kwargs.get("score_threshold") is not None:
            label += f"-thr{float(kwargs['score_threshold']):g}"
        if kwargs.get("target_score_threshold") is not None:
            label += f"-tthr{float(kwargs['target_score_threshold']):g}"
        if kwargs.get("refine"):
            label += "-refine"
        gaps = (("max_plane_gap", DEFAULT_MAX_GAP, "gap"), ("view_plane_gap", DEFAULT_VIEW_MAX_GAP, "vgap"))
        for key, default, part in gaps:
            if kwargs.get(key, default) != default:
                label += f"-{part}{float(kwargs[key]):g}"
        for key in ("runtime", "precision"):
            if kwargs.get(key, "auto") != "auto":
                label += f"-{kwargs[key]}"
        return label

    def bind(self, env) -> None:
        """Keep the env to read its camera calibration and table height (not object state).

        The env's object models that are the files this estimator would read (same mesh path)
        are taken over, and with the support plane their convex hulls computed now (~10 ms each):
        reading a textured mesh costs ~90 ms, which would otherwise land on the first frame that
        shows each object.
        """
        self._env = env.unwrapped
        for m in getattr(self._env, "object_models", ()):
            if m.mesh_path == find_model_files(models_root(self.models_root), m.spec)[0]:
                self._models.setdefault(m.obj_id, m)
                if self.support_plane:
                    self.hull(m.obj_id)

    def set_support_plane(self, T_world_cam: np.ndarray, table_height: float) -> None:
        """Fix the calibration for use without an env: (4, 4) camera -> world, table z in metres."""
        self._plane = (np.asarray(T_world_cam, dtype=np.float64), float(table_height))

    def _calibration(self) -> tuple[np.ndarray, float]:
        """(camera -> world (4, 4) of the camera that took the image, table z in metres): the view's
        camera (:meth:`~ycb_grasp.estimators.base.PoseEstimator.view`), else the fixed one."""
        if self._env is not None:
            return self.camera_pose(self._env.T_world_cam), float(self._env.table_height)
        if self._plane is None:
            raise ValueError("support_plane=True needs the camera pose and table height: bind(env), "
                             "set_support_plane(T_world_cam, table_height), or pass support_plane=False")
        return self.camera_pose(self._plane[0]), self._plane[1]

    def hull(self, obj_id: int) -> np.ndarray:
        """(V, 3) convex-hull vertices of an object's model, metres (cached): its candidate lowest points."""
        return self.object_model(obj_id).hull_vertices

    def extents(self, obj_id: int) -> np.ndarray:
        """(3,) bounding-box size of an object's model, metres (cached)."""
        if obj_id not in self._extents:
            self._extents[obj_id] = self.object_model(obj_id).extents
        return self._extents[obj_id]

    def object_model(self, obj_id: int) -> ObjectModel:
        """The YCB model of ``obj_id`` from ``models_root`` (cached; the bound env's when it is the same file)."""
        if obj_id not in self._models:
            self._models[obj_id] = load_model(obj_id, self.models_root)
        return self._models[obj_id]

    def estimate(self, rgb: np.ndarray, K: np.ndarray) -> list[Estimate]:
        check_inputs(rgb, K)
        return self._estimate_checked([rgb], [np.asarray(K, dtype=np.float64)], [None])[0]

    def estimate_batch(self, images: Sequence[np.ndarray], Ks: np.ndarray | Sequence[np.ndarray],
                       views: Sequence[np.ndarray | None] | None = None,
                       targets: Sequence[int | None] | None = None) -> list[list[Estimate]]:
        """One network call for all the images (:meth:`PoseEstimator.estimate_batch`); each image's
        estimates are refined onto the table under its own view's camera pose, and kept with its own target."""
        images, Ks, views = check_batch(images, Ks, views)
        return self._estimate_checked(images, Ks, views, check_targets(targets, len(images)))

    def _estimate_checked(self, images: list[np.ndarray], Ks: list[np.ndarray], views: list[np.ndarray | None],
                          targets: list[int | None] | None = None) -> list[list[Estimate]]:
        """:meth:`estimate_batch` on inputs already validated (one entry per image in each list)."""
        from yolopose.models.inference import predict

        planes = [self._plane_for(view) for view in views]
        kept = [self._target(t) for t in (targets or [None] * len(images))]
        low = self.score_threshold if self.target_score_threshold is None else self.target_score_threshold
        classes = kept if self.target_score_threshold is not None else None  # the target's best query too
        per_image = predict(self.model, images, Ks, score_threshold=low, precision=self.precision, classes=classes)
        out = [self._estimates(self._kept(d, target), K, plane) for d, K, plane, target in zip(per_image, Ks, planes, kept)]
        if self.refine:
            out = [self._refined(e, image, K, view, target, plane)
                   for e, image, K, view, target, plane in zip(out, images, Ks, views, kept, planes)]
        return out

    def _refined(self, estimates: list[Estimate], rgb: np.ndarray, K: np.ndarray, view: np.ndarray | None,
                 target: int, plane: tuple[np.ndarray, float, float] | None) -> list[Estimate]:
        """``estimates`` with the target's best one refined by render-and-compare, in the image's own camera (the
        fixed one, or the camera of ``view`` / of the current :meth:`~ycb_grasp.estimators.base.PoseEstimator.view`).
        With a :meth:`~ycb_grasp.estimators.base.PoseEstimator.hypotheses` pose of the target, that pose is refined
        in the image too, and the refined pose that matches the image better (lower cost) replaces the estimate
        (its score stays the network's)."""
        from ycb_grasp.estimators.render_compare import RenderCompareRefiner

        if view is not None:
            with self.view(view):
                return self._refined(estimates, rgb, K, None, target, plane)
        best = next((e for e in estimates if e.obj_id == target), None)
        if best is None:
            return estimates
        if self._refiner is None:
            if self._env is None:
                raise ValueError("refine=True renders the bound env's scene: bind(env) first, or pass refine=False")
            self._refiner = RenderCompareRefiner.from_env(self._env)
        # the support plane of _plane_for (camera pose, table height, gap); without it, only the camera's pose
        T_world_cam, table = (self._calibration()[0], None) if plane is None else (plane[0], plane[1:])
        result = self._refiner.refine(rgb, K, estimates, best, self.hull(target), T_world_cam, table)
        prior = (self.hypotheses_world or {}).get(target)
        if prior is not None:  # an earlier view's estimate, refined in this image: the better match wins
            T = invert(T_world_cam) @ prior
            start = Estimate(target, best.score, T[:3, :3], T[:3, 3])
            other = self._refiner.refine(rgb, K, [e for e in estimates if e is not best] + [start], start,
                                         self.hull(target), T_world_cam, table)
            if other.cost_after < result.cost_after:
                result = other
        return [result.estimate if e is best else e for e in estimates]

    def _target(self, given: int | None) -> int | None:
        """The obj_id whose detections may score down to ``target_score_threshold`` (None: off): ``given``,
        else :meth:`~ycb_grasp.estimators.base.PoseEstimator.task_target`."""
        if not self.reads_target:
            return None
        target = given if given is not None else self.task_target(self._env)
        if target is None:
            raise ValueError("target_score_threshold and refine need the episode's target: bind(env) to a YCBGrasp "
                             "env, or estimate under estimator.target(obj_id)")
        return target

    def _kept(self, detections: list, target: int | None) -> list:
        """Detections above ``score_threshold``, and the target's best one above the lower bar when none of
        its own is (``detections`` were taken down to that bar, with the query most probably the target's
        among them whatever its best class). A query taken as the target gives no other detection."""
        if target is None:
            return detections
        kept = [d for d in detections if d.score > self.score_threshold]
        if not any(d.obj_id == target for d in kept):
            best = max((d for d in detections if d.obj_id == target), key=lambda d: d.score, default=None)
            if best is not None:
                kept = [d for d in kept if d.query != best.query or d.query < 0] + [best]
        return kept

    def _plane_for(self, view: np.ndarray | None) -> tuple[np.ndarray, float, float] | None:
        """(camera -> world, table z, max gap) of an image taken at ``view`` (None: the current view), or None
        without refinement."""
        if not self.support_plane:
            return None
        if view is not None:
            with self.view(view):
                return self._plane_for(None)
        gap = self.max_plane_gap if self.view_T_world_cam is None else self.view_plane_gap
        return (*self._calibration(), gap)

    def _estimates(self, detections: list, K: np.ndarray,
                   plane: tuple[np.ndarray, float, float] | None) -> list[Estimate]:
        """One image's detections -> estimates, best score first (EPnP poses for ``yolopose-epnp``)."""
        from yolopose.geometry.pnp import PnPError, solve_ibb_epnp

        out = []
        for d in sorted(detections, key=lambda d: -d.score):
            R, t = d.R, d.t
            if self.pose == "epnp":
                try:
                    res = solve_ibb_epnp(d.keypoints, self.extents(d.obj_id), K)
                except PnPError:
                    continue  # no consistent pose from the keypoints: this detection is a miss
                R, t = res.R, res.t
            if plane is not None:
                T_world_cam, table_height, gap = plane
                t = refine_on_plane(R, t, self.hull(d.obj_id), T_world_cam, table_height, max_gap=gap)
            out.append(Estimate(d.obj_id, d.score, R, t))
        return out

    def close(self) -> None:
        self.model = None
        if self._refiner is not None:
            self._refiner.close()
            self._refiner = None


class YOLOPoseEPnPEstimator(YOLOPoseEstimator):
    """``yolopose-epnp``: the same network; R and t from RANSAC EPnP on its 32 keypoints (the paper's ablation)."""

    name = "yolopose-epnp"
    pose = "epnp"
