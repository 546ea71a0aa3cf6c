"""In-loop grasp success predicted from pose errors and a tolerance map (``ycb-grasp tolerance --predict``).

The model. An estimate of the target with per-axis errors ``e`` (``err_t_table`` = (dx, dy, dz) m,
table frame; ``err_r_obj`` = (rx, ry, rz) rad, a rotation vector in the object frame:
:mod:`ycb_grasp.tools.pose_errors`) succeeds with probability

    P = s0 * prod_a ( f_a(|e_a|) / f_a(0) ),   a in x, y, z (mm) and rx, ry, rz (deg),

where ``s0`` is the object's unperturbed success rate in the map and ``f_a`` the map's monotone fit
of axis ``a`` (:mod:`ycb_grasp.tools.tolerance_report`), interpolated linearly between magnitudes,
held at its last value beyond the largest one (so errors past the grid are predicted optimistically)
and each ratio clipped to [0, 1]. An axis the map did not measure contributes 1; an object with
``s0 = 0`` gets 0. The axes are treated as independent, and a rotation vector's components as
rotations about single axes (exact for one axis, close for small angles). A missed target
(errors null) is a failure: P = 0. Per object, the prediction is the mean of P over its estimates.

Symmetric objects (:data:`ycbv.SYMMETRIC_IDS`: bowl, wood block, both clamps, foam brick): the rotation
error is first reduced to the nearest symmetric equivalent of the truth
(:func:`~ycb_grasp.tools.pose_errors.reduce_symmetric_rotation`), with the symmetries measured on the
mesh (:func:`ycb_grasp.bop.models.detect_symmetries`, as ``render-dataset`` writes them into
``models_info.json``), so a flipped wood block is not an error of 180 degrees. The map itself measures
rotations about the object's axes whatever its shape (a rotation about a symmetry axis shows as a flat
curve).

Where the errors come from:

* ``records``: the ``err_t_table`` / ``err_r_obj`` fields of ``ycb-grasp evaluate`` records
  (``<out>/<label>/episodes.jsonl``), null when the target was missed;
* ``replay``: for records without those fields, the episodes' resets are replayed from the run's
  ``run.json`` (same seed, target and estimator: the same estimate) and the errors measured; a replay
  whose ADD differs from the record's is refused (the env or estimator changed since the run);
* ``csv``: held-out errors, the BOP results CSV of ``yolopose eval`` on a dataset that
  ``ycb-grasp render-dataset`` wrote (:func:`ycb_grasp.tools.heldout_errors.csv_errors`: the best-scoring
  estimate of each annotated object's class above ``score_threshold``; pass the threshold the estimator runs
  with in the loop, 0.40 for the shipped checkpoint, since ``yolopose eval`` keeps every detection).
  The measured success still comes from the records.

Output (``out``): ``prediction.json`` (per run and object: episodes, measured and predicted success;
overall: the mean over episodes, the prediction weighted by the records' episodes per object),
``prediction.md`` and ``prediction.png`` (predicted against measured per object, one colour per run).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from ycbv import CLASS_NAMES, SYMMETRIC_IDS
from ycb_grasp.estimators.offset import AXES
from ycb_grasp.tools.heldout_errors import csv_errors
from ycb_grasp.tools.pose_errors import reduce_symmetric_rotation
from ycb_grasp.tools.records import RECORDS, RUN_FILE, load_records
from ycb_grasp.tools.report import pyplot
from ycb_grasp.tools.tolerance_report import load_map

ERROR_FIELDS = ("err_t_table", "err_r_obj")
PREDICTION_FILES = ("prediction.json", "prediction.md", "prediction.png")


# ---------------------------------------------------------------------- the model
def axis_magnitudes(err_t_table: Sequence[float], err_r_obj: Sequence[float]) -> dict[str, float]:
    """|error| per axis in the map's units: mm for x, y, z and degrees for rx, ry, rz."""
    t = np.abs(np.asarray(err_t_table, dtype=np.float64)) * 1000.0
    r = np.degrees(np.abs(np.asarray(err_r_obj, dtype=np.float64)))
    if t.shape != (3,) or r.shape != (3,) or not (np.isfinite(t).all() and np.isfinite(r).all()):
        raise ValueError(f"err_t_table and err_r_obj must be 3 finite numbers each, got {err_t_table} and {err_r_obj}")
    return dict(zip(AXES, [*t, *r]))


def success_probability(entry: dict[str, Any], err_t_table: Sequence[float] | None,
                        err_r_obj: Sequence[float] | None) -> float:
    """P(success) of one estimate (module docstring) from one object's map ``entry``; 0 for a miss (None)."""
    if err_t_table is None or err_r_obj is None:
        return 0.0
    s0 = entry["unperturbed"]["rate"]
    if not s0:
        return 0.0
    p = float(s0)
    for axis, e in axis_magnitudes(err_t_table, err_r_obj).items():
        c = entry["axes"].get(axis)
        if c is None:
            continue
        pts = [(m, f) for m, f in zip(c["magnitudes"], c["fit"]) if f is not None]
        if not pts or pts[0][1] <= 0:
            return 0.0
        m, f = np.array(pts, dtype=np.float64).T
        p *= float(np.clip(np.interp(e, m, f) / f[0], 0.0, 1.0))
    return p


# ---------------------------------------------------------------------- symmetries
def symmetries(obj_ids: Iterable[int]) -> dict[int, tuple[np.ndarray, tuple[np.ndarray, ...]]]:
    """(discrete (K, 4, 4), continuous axes) measured on the mesh, for the symmetric objects among ``obj_ids``."""
    from ycb_grasp.bop.models import detect_symmetries
    from ycb_grasp.sim.objects import load_model

    out = {}
    for k in sorted(set(obj_ids) & SYMMETRIC_IDS):
        s = detect_symmetries(load_model(CLASS_NAMES[k - 1]))
        out[k] = (s.discrete, tuple(axis for axis, _ in s.continuous))
    return out


def reduced(err_r_obj: Sequence[float] | None, obj_id: int, syms: dict) -> list[float] | None:
    """``err_r_obj`` reduced over the object's symmetries (unchanged for an asymmetric object or a miss)."""
    if err_r_obj is None or obj_id not in syms:
        return None if err_r_obj is None else [float(v) for v in err_r_obj]
    discrete, axes = syms[obj_id]
    return reduce_symmetric_rotation(err_r_obj, discrete, axes).tolist()


# ---------------------------------------------------------------------- error sources
def records_path(path: str | os.PathLike) -> Path:
    """An ``episodes.jsonl``, or the run folder holding one."""
    path = Path(path)
    if path.is_dir():
        path = path / RECORDS
    if not path.is_file():
        raise ValueError(f"{path} not found: pass the episodes.jsonl of a `ycb-grasp evaluate` run (or its folder)")
    return path


class ReplayWorker:
    """Resets a run's env on recorded episodes and measures the target estimate's per-axis errors."""

    def __init__(self, run_info: dict[str, Any], threads: int | None = None) -> None:
        from ycb_grasp.tools.episodes import EpisodeConfig, EstimatorSpec, PolicySpec, worker_runner

        est = run_info["estimator"]
        self.runner = worker_runner(EpisodeConfig(**run_info["episode_config"]), EstimatorSpec(est["name"], est["kwargs"]),
                                    PolicySpec(), threads=threads)

    def errors(self, target: str, seed: int) -> dict[str, Any]:
        """``object``, ``seed``, ``add`` (m or None) and the error fields of that episode's estimate."""
        from ycb_grasp.tools.episodes import pose_error_components

        _, info = self.runner.env.reset(seed=seed, options={"target": target})
        u = self.runner.env.unwrapped
        add = float(info["target_add"]) if u.target_estimate is not None else None
        return {"object": target, "seed": seed, "add": add, **pose_error_components(u)}

    def close(self) -> None:
        self.runner.close()


def replay_worker(run_info: dict[str, Any], threads: int | None = None) -> ReplayWorker:
    return ReplayWorker(run_info, threads)


def replay_errors(records: list[dict[str, Any]], run_file: Path, workers: int = 1,
                  progress: bool = True) -> list[dict[str, Any]]:
    """``records`` with the error fields measured by replaying their resets (see the module docstring)."""
    from ycb_grasp.tools.backends import map_workers

    if not run_file.is_file():
        raise ValueError(f"{run_file} not found: --replay rebuilds the run's env and estimator from it")
    run_info = json.loads(run_file.read_text())
    by_key = {(r["object"], r["seed"]): dict(r) for r in records}
    items = [(r["object"], r["seed"]) for r in records]
    for got in tqdm(map_workers(replay_worker, (run_info,), "errors", items, workers=workers), total=len(items),
                    desc=f"replay {run_file.parent.name}", unit="episode", disable=not progress):
        rec = by_key[(got["object"], got["seed"])]
        if (rec["add"] is None) != (got["add"] is None) or (
                rec["add"] is not None and abs(rec["add"] - got["add"]) > 1e-4 + 1e-3 * rec["add"]):
            raise ValueError(f"{run_file.parent}: the replay of ({got['object']}, seed {got['seed']}) gives ADD "
                             f"{got['add']} m, the record {rec['add']} m: the env or estimator changed since that run; "
                             "rerun it with `ycb-grasp evaluate` instead")
        rec.update(err_t_table=got["err_t_table"], err_r_obj=got["err_r_obj"])
    return [by_key[k] for k in items]


# ---------------------------------------------------------------------- prediction
def predict_objects(tmap: dict[str, Any], measured: list[dict[str, Any]], errors: list[dict[str, Any]],
                    syms: dict | None = None) -> dict[str, Any]:
    """Measured (from ``measured``'s ``success``) and predicted (from ``errors``' error fields) success per
    object of the map, and overall; ``syms`` as :func:`symmetries` returns (None: no reduction)."""
    syms = syms or {}
    by_object: dict[str, list[float]] = {}
    for r in errors:
        if r["object"] not in tmap["objects"]:
            continue
        obj_id = tmap["objects"][r["object"]]["obj_id"]
        p = success_probability(tmap["objects"][r["object"]], r["err_t_table"], reduced(r["err_r_obj"], obj_id, syms))
        by_object.setdefault(r["object"], []).append(p)
    outcomes: dict[str, list[bool]] = {}
    for r in measured:
        outcomes.setdefault(r["object"], []).append(bool(r["success"]))
    objects, unmapped = {}, sorted(set(outcomes) - set(tmap["objects"]))
    for name in tmap["objects"]:
        if name not in outcomes or name not in by_object:
            continue
        wins = outcomes[name]
        objects[name] = {"episodes": len(wins), "measured": float(np.mean(wins)),
                         "predicted": float(np.mean(by_object[name])), "error_samples": len(by_object[name])}
    if not objects:
        raise ValueError("no object has both measured episodes and pose errors in the map's objects "
                         f"({', '.join(tmap['objects'])})")
    n = sum(o["episodes"] for o in objects.values())
    overall = {"episodes": n, "measured": sum(o["measured"] * o["episodes"] for o in objects.values()) / n,
               "predicted": sum(o["predicted"] * o["episodes"] for o in objects.values()) / n}
    overall["difference"] = overall["predicted"] - overall["measured"]
    overall["mean_abs_object_difference"] = float(np.mean([abs(o["predicted"] - o["measured"])
                                                            for o in objects.values()]))
    return {"objects": objects, "overall": overall, "unmapped_objects": unmapped}


def prediction_markdown(result: dict[str, Any]) -> str:
    """One table per run (per object: episodes, measured, predicted) and an overall table."""
    lines = ["Grasp success predicted from pose errors and the tolerance map, against the measured one "
             "(closed loop). Overall: the mean over episodes, the prediction weighted by the episodes per object.", "",
             "| run | errors from | episodes | measured % | predicted % | predicted - measured (points) | "
             "mean abs. per-object difference (points) |", "|---|---|---:|---:|---:|---:|---:|"]
    for label, run in result["runs"].items():
        t = run["overall"]
        lines.append(f"| {label} | {run['errors_from']} | {t['episodes']} | {100 * t['measured']:.1f} | "
                     f"{100 * t['predicted']:.1f} | {100 * t['difference']:+.1f} | "
                     f"{100 * t['mean_abs_object_difference']:.1f} |")
    for label, run in result["runs"].items():
        lines += ["", f"### {label}", "", "| object | episodes | measured % | predicted % |", "|---|---:|---:|---:|"]
        for name, o in run["objects"].items():
            lines.append(f"| {name} | {o['episodes']} | {100 * o['measured']:.0f} | {100 * o['predicted']:.0f} |")
        if run["unmapped_objects"]:
            lines += ["", "Not in the map (left out): " + ", ".join(run["unmapped_objects"])]
    return "\n".join(lines) + "\n"


def plot_prediction(result: dict[str, Any], path: Path) -> None:
    """Predicted against measured success: small points per object, a large one per run overall."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    ax.plot([0, 100], [0, 100], color="0.6", lw=1)
    for (label, run), colour in zip(result["runs"].items(), (f"C{i}" for i in range(100))):
        o = list(run["objects"].values())
        ax.scatter([100 * x["measured"] for x in o], [100 * x["predicted"] for x in o], s=[6 + 3 * x["episodes"] for x in o],
                   color=colour, alpha=0.4)
        t = run["overall"]
        ax.scatter([100 * t["measured"]], [100 * t["predicted"]], s=120, color=colour, edgecolor="k", marker="D",
                   label=f"{label} ({100 * t['difference']:+.1f})")
    ax.set_xlabel("measured success (%)")
    ax.set_ylabel("predicted success (%)")
    ax.set_xlim(-3, 103)
    ax.set_ylim(-3, 103)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title("Tolerance-map prediction per object (dots) and run (diamonds)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def predict_runs(map_path: str | os.PathLike, runs: Sequence[str | os.PathLike], out: str | os.PathLike,
                 errors_csv: str | os.PathLike | None = None, dataset: str | os.PathLike | None = None,
                 split: str = "test", score_threshold: float = 0.0, replay: bool = False, workers: int = 1,
                 progress: bool = True, plane_gap: float | None = None) -> dict[str, Any]:
    """Predicted against measured success for each run in ``runs`` (``episodes.jsonl`` files or run folders);
    writes ``out/prediction.{json,md,png}`` and returns the JSON's dict.

    Errors come from the records, from a replay of their resets (``replay``, for records without the
    error fields) or, with ``errors_csv`` and ``dataset``, from held-out estimates (module docstring),
    moved onto the table with the support plane's ``plane_gap`` first when it is given
    (:func:`ycb_grasp.tools.heldout_errors.csv_errors`).

    Raises:
        ValueError: a missing map or records file, records without error fields (and no ``replay`` or CSV),
            a replay that does not reproduce its records, a dataset without camera poses.
    """
    tmap = load_map(map_path)
    held_out = csv_errors(errors_csv, dataset, split, score_threshold, plane_gap) if errors_csv is not None else None
    result: dict[str, Any] = {"threshold": tmap["threshold"], "runs": {}}
    loaded = []
    for run in runs:
        path = records_path(run)
        records = load_records(path)
        if not records:
            raise ValueError(f"{path} holds no episode")
        label = path.parent.name
        if any(label == other[0] for other in loaded):
            label = f"{path.parent.parent.name}/{label}"
        if held_out is not None:
            errors, source = held_out, f"csv {Path(errors_csv).name}"
        elif all(all(k in r for k in ERROR_FIELDS) for r in records):
            errors, source = records, "records"
        elif replay:
            errors, source = replay_errors(records, path.parent / RUN_FILE, workers, progress), "replay"
        else:
            raise ValueError(f"{path}: records without {' / '.join(ERROR_FIELDS)}; pass --replay to measure them by "
                             "replaying the episodes' resets, or --errors-csv with --dataset")
        loaded.append((label, path, records, errors, source))
    used = {tmap["objects"][r["object"]]["obj_id"] for _, _, _, errs, _ in loaded for r in errs
            if r["object"] in tmap["objects"]}
    syms = symmetries(used)
    for label, path, records, errors, source in loaded:
        result["runs"][label] = {"records": f"{path.parent.name}/{path.name}", "errors_from": source,
                                 **predict_objects(tmap, records, errors, syms)}
    result["symmetry_reduced_objects"] = [CLASS_NAMES[k - 1] for k in sorted(syms)]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "prediction.json").write_text(json.dumps(result, indent=2))
    (out / "prediction.md").write_text(prediction_markdown(result))
    plot_prediction(result, out / "prediction.png")
    return result

