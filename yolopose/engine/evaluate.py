"""``yolopose eval``: YCB-Video evaluation of a checkpoint on a BOP split.

Protocol (PoseCNN / YOLOPose on YCB-V): for every annotated object of an image (visibility at
least the reader's threshold, 0.1 by default) the detection of its class with the highest score
is scored; a class without detection counts as a miss (infinite error). Three pose variants of
the same detections give the paper's Table 3 rows:

* ``ibb_epnp``: R and t from RANSAC EPnP on the 32 predicted keypoints;
* ``ibb_epnp_r_head_t``: R from EPnP, t from the translation head;
* ``ibb_rotest_r_head_t``: R from RotEst, t from the head (the network's pose, Table 1).

Outputs in ``--out``: ``results.md`` and ``results.json`` (per-class Table 1 layout of the
RotEst variant with AUC of ADD-S, AUC of ADD(-S) and ADD(-S) 0.1d, the Table 3 rows, mean
inference time per image), the BOP results file ``yolopose_<dataset>-<split>.csv``
(translations in mm, per-image time in s), and with ``--visualize N`` the first N overlays in
``vis/``. Inference time is the wall time of :func:`yolopose.models.inference.predict` (resize,
network, decoding) per image, after one warm-up batch; EPnP time is reported separately. The
network runs on ``runtime`` (:mod:`yolopose.engine.runtime`: ``auto`` = OpenVINO on the CPU) in
``precision``; ``int8`` (OpenVINO only) reads the IR that ``yolopose quantize`` wrote beside the
checkpoint.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from yolopose.checkpoint_format import resolve_checkpoint
from yolopose.data.bop import BopDataset, BopSample
from yolopose.data.bop_results import PoseEstimate, write_bop_csv
from yolopose.data.object_models import ObjectModels, load_object_models, models_dir_of_split
from ycbv import SYMMETRIC_IDS as YCBV_SYMMETRIC_IDS
from yolopose.engine.checkpoint import load
from yolopose.engine.options import EvalOptions
from yolopose.engine.runtime import build_runtime, resolve_runtime
from yolopose.geometry.metrics import COLUMNS, PoseEvaluator, ResultsTable
from yolopose.geometry.pnp import VARIANTS, PnPError, solve_ibb_epnp
from yolopose.models.inference import Detection, predict
from yolopose.precision import INT8, resolve_inference_precision
from yolopose.visualize import PosedObject, pose_overlay, save_overlay

MAIN_VARIANT = "ibb_rotest_r_head_t"
#: Instances whose visible fraction is below this are also scored on their own ("occluded").
OCCLUDED_BELOW = 0.5
VARIANT_LABELS = {
    "ibb_epnp": "IBB + EPnP",
    "ibb_epnp_r_head_t": "IBB + EPnP for R; head for t",
    "ibb_rotest_r_head_t": "IBB + RotEst for R and head for t",
}


@dataclass
class EvalReport:
    """What :func:`evaluate` produced: the tables, the Markdown text and the written files."""

    table: ResultsTable
    ablation: dict[str, dict[str, float | None]]
    inference_time_s: float
    epnp_time_s: float
    markdown: str
    out: Path
    csv_path: Path
    json_path: Path
    markdown_path: Path
    overlays: list[Path]


def best_per_class(detections: list[Detection]) -> dict[int, Detection]:
    """The highest-scoring detection of every class present (YCB-V protocol)."""
    best: dict[int, Detection] = {}
    for d in detections:
        if d.obj_id not in best or d.score > best[d.obj_id].score:
            best[d.obj_id] = d
    return best


def variant_poses(detection: Detection | None, extents: np.ndarray, K: np.ndarray) -> dict[str, tuple]:
    """(R, t) of every Table 3 variant for one detection; (None, None) = miss.

    One EPnP solve serves both EPnP rows; a failed solve is a miss for them (the protocol's
    counting), while the RotEst row keeps the network's pose.
    """
    if detection is None:
        return {v: (None, None) for v in VARIANTS}
    try:
        pnp = solve_ibb_epnp(detection.keypoints, extents, K)
        epnp = {"ibb_epnp": (pnp.R, pnp.t), "ibb_epnp_r_head_t": (pnp.R, detection.t)}
    except PnPError:
        epnp = {"ibb_epnp": (None, None), "ibb_epnp_r_head_t": (None, None)}
    return {**epnp, "ibb_rotest_r_head_t": (detection.R, detection.t)}


def _score_image(sample: BopSample, best: dict[int, Detection], objects: ObjectModels,
                 evaluators: dict[str, PoseEvaluator]) -> float:
    """Add every annotated object of one image to the evaluators; returns the seconds spent in EPnP."""
    seconds = 0.0
    for obj in sample.objects:
        tic = time.perf_counter()
        poses = variant_poses(best.get(obj.obj_id), objects.extents[obj.obj_id], sample.K)
        seconds += time.perf_counter() - tic
        for variant, pose in poses.items():
            evaluators[variant].add(obj.obj_id, obj.R, obj.t, *pose)
    return seconds


def _score_occluded(sample: BopSample, best: dict[int, Detection], evaluator: PoseEvaluator) -> None:
    """Add the instances of one image that are less than :data:`OCCLUDED_BELOW` visible (main variant)."""
    for obj in sample.objects:
        if obj.visib_fract < OCCLUDED_BELOW:
            d = best.get(obj.obj_id)
            evaluator.add(obj.obj_id, obj.R, obj.t, *((d.R, d.t) if d is not None else (None, None)))


def _occluded_summary(evaluator: PoseEvaluator) -> dict:
    """Instance count and class-mean AUCs of the occluded instances (``instances`` 0: none in the split)."""
    table = evaluator.table()
    count = sum(r.count for r in table.rows)
    return {"visib_fract_below": OCCLUDED_BELOW, "instances": count, **(table.mean() if count else {})}


def _evaluator(objects: ObjectModels, class_names: tuple[str, ...]) -> PoseEvaluator:
    names = {i: class_names[i - 1] for i in objects.obj_ids if i <= len(class_names)}
    return PoseEvaluator(objects.points, objects.diameters, objects.symmetric_ids, names)


def _evaluators(objects: ObjectModels, class_names: tuple[str, ...]) -> dict[str, PoseEvaluator]:
    return {v: _evaluator(objects, class_names) for v in VARIANTS}


def _ablation_rows(evaluators: dict[str, PoseEvaluator]) -> dict[str, dict[str, float | None]]:
    """Table 3: per variant the class means of ADD(-S) 0.1d, AUC ADD-S and AUC ADD(-S)."""
    return {v: evaluators[v].table().mean() for v in VARIANTS}


def _markdown(title: str, table: ResultsTable, ablation: dict, inference_s: float, epnp_s: float, info: dict) -> str:
    def fmt(v: float | None) -> str:
        return "-" if v is None else f"{v:.1f}"

    lines = [f"# YOLOPose evaluation: {title}", "",
             f"Checkpoint `{info['checkpoint']}`, {info['images']} images, {info['instances']} object instances, "
             f"device {info['device']}, batch {info['batch']}, runtime {info['runtime']}, precision {info['precision']}"
             + (f" (layers left in float: {info['float_precision']})" if "float_precision" in info else "") + ".", "",
             "## Per-class results (Table 1 layout; IBB + RotEst for R and head for t)", "",
             "Percentages; `*` = symmetric (ADD-S inside ADD(-S)); AUC over thresholds 0-0.1 m.", "",
             table.to_markdown(), "",
             "## Ablation (Table 3 layout; class means)", "",
             "| Method | " + " | ".join(h for _, h in COLUMNS) + " |",
             "|---|" + "---:|" * len(COLUMNS)]
    for v in VARIANTS:
        lines.append(f"| {VARIANT_LABELS[v]} | " + " | ".join(fmt(ablation[v][k]) for k, _ in COLUMNS) + " |")
    lines += ["", "## Inference time", "",
              "| Stage | Mean time per image [s] |", "|---|---:|",
              f"| YOLOPose (resize, network, decoding) | {inference_s:.4f} |",
              f"| EPnP on the detections (ablation rows only) | {epnp_s:.4f} |"]
    if not info["models_hash_matches"]:
        lines += ["", "Note: the checkpoint was trained on other object model files than this dataset's models/ "
                      "(different models hash)."]
    return "\n".join(lines) + "\n"


def evaluate(options: EvalOptions, network_hook: Callable | None = None) -> EvalReport:
    """Evaluate a checkpoint on ``options.data / options.split`` and write the report (module docstring).

    ``network_hook``: a forward hook (``nn.Module.register_forward_hook``'s signature; a returned dict
    replaces the network's outputs) on the torch network for this call only, for experiments that
    change an output (``benchmarks/experiments/depth_probe.py``); it needs ``runtime="torch"``.
    """
    if options.batch < 1:
        raise ValueError(f"--batch must be >= 1, got {options.batch}")
    if options.visualize < 0:
        raise ValueError(f"--visualize must be >= 0, got {options.visualize}")
    if options.device == "cuda" and not torch.cuda.is_available():
        raise ValueError("--device cuda was asked for but CUDA is not available; use --device cpu")
    samples = list(BopDataset(options.data, options.split, targets=options.targets))
    objects = load_object_models(models_dir_of_split(Path(options.data) / options.split), YCBV_SYMMETRIC_IDS)
    ckpt_path = resolve_checkpoint(options.checkpoint)
    runtime = resolve_runtime(options.runtime, options.device)
    precision = resolve_inference_precision(options.precision, runtime, options.device)
    ckpt = load(ckpt_path, device=options.device)
    if network_hook is not None:
        if runtime != "torch":
            raise ValueError(f"a network hook runs on the torch network; this evaluation resolved runtime {runtime!r}: "
                             "pass runtime='torch'")
        ckpt.model.register_forward_hook(network_hook)  # the model is this call's own
    model = build_runtime(ckpt.model, runtime, options.precision, checkpoint=ckpt_path)
    if options.max_images is not None:
        samples = samples[: options.max_images]
    if not samples:
        raise ValueError(f"{Path(options.data) / options.split} holds no images to evaluate")
    out = Path(options.out) if options.out is not None else ckpt_path.parent / f"eval_{options.split}"
    out.mkdir(parents=True, exist_ok=True)
    evaluators = _evaluators(objects, ckpt.class_names)
    occluded = _evaluator(objects, ckpt.class_names)
    estimates: list[PoseEstimate] = []
    overlays: list[Path] = []
    net_times, epnp_times, instances = [], [], 0

    first = samples[: options.batch]  # warm-up batch, not timed
    predict(model, [s.load_image() for s in first], [s.K for s in first], score_threshold=options.score_threshold,
            precision=options.precision)
    bar = tqdm(total=len(samples), desc="eval", unit="img", disable=not options.progress)
    for start in range(0, len(samples), options.batch):
        chunk = samples[start:start + options.batch]
        images = [s.load_image() for s in chunk]
        tic = time.perf_counter()
        detections = predict(model, images, [s.K for s in chunk], score_threshold=options.score_threshold,
                             precision=options.precision)
        per_image = (time.perf_counter() - tic) / len(chunk)
        for sample, image, dets in zip(chunk, images, detections):
            net_times.append(per_image)
            best = best_per_class(dets)
            estimates += [PoseEstimate(sample.scene_id, sample.im_id, d.obj_id, d.score, d.R, d.t, per_image)
                          for d in best.values()]
            instances += len(sample.objects)
            epnp_times.append(_score_image(sample, best, objects, evaluators))
            _score_occluded(sample, best, occluded)
            if len(overlays) < options.visualize:
                matched = [best[o.obj_id] for o in sample.objects if o.obj_id in best]
                preds = [PosedObject(d.obj_id, d.R, d.t, d.keypoints) for d in matched]
                gts = [PosedObject(o.obj_id, o.R, o.t) for o in sample.objects]
                overlay = pose_overlay(image, sample.K, preds, gts, objects.meshes)
                overlays.append(save_overlay(out / "vis" / f"{sample.scene_id:06d}_{sample.im_id:06d}.png", overlay))
        bar.update(len(chunk))
    bar.close()

    table = evaluators[MAIN_VARIANT].table()
    occluded_summary = _occluded_summary(occluded)
    ablation = _ablation_rows(evaluators)
    inference_s, epnp_s = float(np.mean(net_times)), float(np.mean(epnp_times))
    dataset_name = Path(options.data).resolve().name
    csv_path = write_bop_csv(out / f"yolopose_{dataset_name}-{options.split}.csv", estimates)
    info = {"checkpoint": str(ckpt_path), "data": str(options.data), "split": options.split, "images": len(samples),
            "instances": instances, "device": options.device, "batch": options.batch,
            "score_threshold": options.score_threshold, "models_hash_matches": ckpt.models_hash == objects.models_hash,
            "precision": precision, "runtime": runtime}
    if precision == INT8:
        info["float_precision"] = model.float_precision  # of the layers NNCF left in float
    markdown = _markdown(f"{dataset_name}/{options.split}", table, ablation, inference_s, epnp_s, info)
    if occluded_summary["instances"]:
        o = occluded_summary
        markdown += (f"\n## Occluded instances (visible fraction < {OCCLUDED_BELOW:g})\n\n{o['instances']} instances: "
                     f"AUC ADD-S {o['auc_add_s']:.1f}, AUC ADD(-S) {o['auc_add_or_s']:.1f}, "
                     f"ADD(-S) 0.1d {o['add_or_s_01d']:.1f} (class means).\n")
    json_path = out / "results.json"
    json_path.write_text(json.dumps({**info, "table1": table.to_dict(),
                                     "table3": {VARIANT_LABELS[v]: ablation[v] for v in VARIANTS},
                                     "inference_time_s": inference_s, "epnp_time_s": epnp_s,
                                     "occluded": occluded_summary, "bop_csv": csv_path.name}, indent=2))
    markdown_path = out / "results.md"
    markdown_path.write_text(markdown)
    return EvalReport(table, ablation, inference_s, epnp_s, markdown, out, csv_path, json_path, markdown_path, overlays)

