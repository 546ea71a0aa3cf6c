"""yolopose eval: report files, BOP CSV columns and units, metric wiring with an oracle, overlays."""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
import torch

from yolopose_data import NETWORK_OVERRIDES, OBJ_IDS, tiny_dataset
from yolopose.cli import load_config, main
from yolopose.data.bop import BopDataset
from yolopose.data.bop_results import HEADER, PoseEstimate, read_bop_csv, write_bop_csv
from yolopose.data.object_models import load_object_models
from ycbv import CLASS_NAMES as YCBV_CLASS_NAMES
from ycbv import SYMMETRIC_IDS as YCBV_SYMMETRIC_IDS
from yolopose.engine import evaluate as evaluate_module
from yolopose.engine.checkpoint import save
from yolopose.engine.evaluate import VARIANT_LABELS, best_per_class, variant_poses
from yolopose.geometry.keypoints import ibb_keypoints_3d, project
from yolopose.models.inference import Detection, predict
from yolopose.models.model import YOLOPose



@pytest.fixture(scope="module")
def tiny(tmp_path_factory, ycb_root) -> Path:
    return tiny_dataset(tmp_path_factory)


@pytest.fixture(scope="module")
def objects(tiny):
    return load_object_models(tiny / "models", YCBV_SYMMETRIC_IDS)


@pytest.fixture(scope="module")
def checkpoint(tiny, objects, tmp_path_factory) -> Path:
    """An untrained small network saved as a checkpoint (eval mechanics do not need accuracy)."""
    config = load_config("small", NETWORK_OVERRIDES)
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("ckpt") / "untrained"
    save(path, YOLOPose(config, YCBV_CLASS_NAMES), config, YCBV_CLASS_NAMES, objects.models_hash)
    return path


def _csv_rows(path: Path) -> list[dict]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def test_eval_writes_table_json_markdown_and_bop_csv_in_mm(tiny, checkpoint, tmp_path):
    out = tmp_path / "report"
    assert main(["eval", "--data", str(tiny), "--checkpoint", str(checkpoint), "--out", str(out),
                 "--visualize", "2", "--no-progress", "--runtime", "torch"]) == 0  # compared with torch's predict below
    md = (out / "results.md").read_text()
    assert "runtime torch" in md
    for row in ("| cracker_box |", "| mustard_bottle |", "| bowl* |", "| MEAN |", *VARIANT_LABELS.values()):
        assert row in md
    report = json.loads((out / "results.json").read_text())
    samples = list(BopDataset(tiny, "test"))
    assert report["images"] == len(samples) == 6
    assert [c["obj_id"] for c in report["table1"]["classes"]] == list(OBJ_IDS)
    assert sum(c["count"] for c in report["table1"]["classes"]) == report["instances"] == sum(len(s.objects) for s in samples)
    assert set(report["table3"]) == set(VARIANT_LABELS.values())
    assert report["inference_time_s"] > 0 and report["models_hash_matches"] is True

    csv_path = out / f"yolopose_{tiny.name}-test.csv"
    with csv_path.open() as f:
        assert f.readline().strip() == ",".join(HEADER)
    rows = _csv_rows(csv_path)
    model = YOLOPose.from_pretrained(checkpoint)
    expected = {}
    for s in samples:
        for obj_id, d in best_per_class(predict(model, s.load_image(), s.K, score_threshold=0.0)).items():
            expected[(s.scene_id, s.im_id, obj_id)] = d
    assert len(rows) == len(expected)
    times = {}
    for row in rows:
        d = expected[(int(row["scene_id"]), int(row["im_id"]), int(row["obj_id"]))]
        np.testing.assert_allclose(np.array(row["t"].split(), float), d.t * 1000.0, atol=1e-3)  # millimetres
        np.testing.assert_allclose(np.array(row["R"].split(), float).reshape(3, 3), d.R, atol=1e-5)  # row-major
        assert float(row["score"]) == pytest.approx(d.score, abs=1e-5)
        times.setdefault((row["scene_id"], row["im_id"]), set()).add(row["time"])
    assert all(len(t) == 1 and float(next(iter(t))) > 0 for t in times.values())  # one time per image
    pngs = sorted((out / "vis").glob("*.png"))
    assert len(pngs) == 2
    image = cv2.imread(str(pngs[0]))
    assert image.shape == (72, 192, 3)  # keypoints panel | contours panel


def _oracle(samples, objects, drop: tuple[int, int, int] | None = None):
    """A stand-in for predict() returning every ground-truth object as a perfect detection."""
    by_image = {s.load_image().tobytes(): s for s in samples}

    def fake_predict(model, images, Ks, score_threshold, precision="auto"):
        out = []
        for image, K in zip(images, Ks):
            s = by_image[image.tobytes()]
            dets = []
            for o in s.objects:
                if drop == (s.scene_id, s.im_id, o.obj_id):
                    continue
                kps = project(ibb_keypoints_3d(objects.extents[o.obj_id]), o.R, o.t, K)
                dets.append(Detection(o.obj_id, None, 0.9, np.zeros(4), o.R, o.t, kps))
                dets.append(Detection(o.obj_id, None, 0.2, np.zeros(4), o.R.T, o.t + 0.3, kps))  # lower score: ignored
            out.append(dets)
        return out

    return fake_predict


def test_eval_scores_a_perfect_estimator_100_and_counts_misses(tiny, checkpoint, objects, tmp_path, monkeypatch):
    samples = list(BopDataset(tiny, "test"))
    first = samples[0]
    dropped = (first.scene_id, first.im_id, first.objects[0].obj_id)
    monkeypatch.setattr(evaluate_module, "predict", _oracle(samples, objects, drop=dropped))
    report = evaluate_module.evaluate(evaluate_module.EvalOptions(
        data=tiny, checkpoint=checkpoint, out=tmp_path / "oracle", visualize=1, progress=False))
    for row in report.table.rows:
        n = sum(o.obj_id == row.obj_id for s in samples for o in s.objects)
        expected = 100.0 * (n - 1) / n if row.obj_id == dropped[2] else 100.0
        assert row.count == n
        assert row.add_or_s_01d == pytest.approx(expected)
        assert row.auc_add_s == pytest.approx(expected, abs=1e-3) and row.auc_add_or_s == pytest.approx(expected, abs=1e-3)
    occluded = json.loads(report.json_path.read_text())["occluded"]  # the < 0.5 visible instances, scored again
    assert occluded["instances"] == sum(o.visib_fract < 0.5 for s in samples for o in s.objects)
    for variant, means in report.ablation.items():  # EPnP on exact keypoints recovers the exact pose
        assert means == pytest.approx(report.table.mean(), abs=1e-3), variant
    estimates = read_bop_csv(report.csv_path)
    gt = {(s.scene_id, s.im_id, o.obj_id): o for s in samples for o in s.objects}
    assert len(estimates) == len(gt) - 1
    for e in estimates:
        np.testing.assert_allclose(e.t, gt[(e.scene_id, e.im_id, e.obj_id)].t, atol=1e-6)
        assert e.score == pytest.approx(0.9)
    overlay = cv2.cvtColor(cv2.imread(str(report.overlays[0])), cv2.COLOR_BGR2RGB)
    right = overlay[:, overlay.shape[1] // 2:]
    assert ((right == (0, 0, 255)).all(-1)).sum() > 20  # predicted contours in blue (drawn over the green GT)
    assert ((overlay[:, : overlay.shape[1] // 2] == (255, 0, 0)).all(-1)).sum() > 5  # keypoint corners in red


def test_occluded_instances_are_scored_on_their_own(tiny, objects):
    sample = list(BopDataset(tiny, "test"))[0]
    hidden, seen = (dataclasses.replace(o, visib_fract=v) for o, v in zip(sample.objects[:2], (0.3, 0.8)))
    sample = dataclasses.replace(sample, objects=(hidden, seen))
    perfect = {o.obj_id: SimpleNamespace(R=o.R, t=o.t) for o in sample.objects}
    evaluator = evaluate_module._evaluators(objects, tuple(YCBV_CLASS_NAMES))[evaluate_module.MAIN_VARIANT]
    evaluate_module._score_occluded(sample, perfect, evaluator)
    summary = evaluate_module._occluded_summary(evaluator)
    assert summary["instances"] == 1 and summary["auc_add_s"] == pytest.approx(100.0, abs=1e-3)
    evaluate_module._score_occluded(sample, {}, evaluator)  # the same instance missed in another image
    assert evaluate_module._occluded_summary(evaluator)["auc_add_s"] == pytest.approx(50.0, abs=1e-3)


def test_bop_csv_round_trip_and_millimetres(tmp_path):
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    path = write_bop_csv(tmp_path / "m_ycbv-test.csv", [PoseEstimate(48, 1, 13, 0.75, R, np.array([0.1, -0.02, 0.8]), 0.02)])
    line = path.read_text().splitlines()[1]
    assert line == ("48,1,13,0.750000,0.000000 -1.000000 0.000000 1.000000 0.000000 0.000000 0.000000 0.000000 1.000000,"
                    "100.000000 -20.000000 800.000000,0.020000")
    (back,) = read_bop_csv(path)
    np.testing.assert_allclose(back.R, R)
    np.testing.assert_allclose(back.t, [0.1, -0.02, 0.8])
    bad = tmp_path / "bad.csv"
    bad.write_text("scene_id,im_id\n1,2\n")
    with pytest.raises(ValueError, match="header"):
        read_bop_csv(bad)


def test_best_per_class_takes_the_highest_score_wherever_it_stands():
    def det(obj_id: int, score: float) -> Detection:
        return Detection(obj_id, None, score, np.zeros(4), np.eye(3), np.array([0.0, 0.0, score]), np.zeros((32, 2)))

    dets = [det(5, 0.3), det(2, 0.1), det(5, 0.8), det(5, 0.5), det(2, 0.6)]  # best of class 5 is neither first nor last
    best = best_per_class(dets)
    assert set(best) == {2, 5} and best[5] is dets[2] and best[2] is dets[4]
    assert best_per_class([]) == {}


def test_variant_poses_count_a_failed_epnp_as_a_miss_of_the_epnp_rows_only():
    K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
    extents, R, t = np.array([0.09, 0.16, 0.21]), np.eye(3), np.array([0.02, -0.01, 0.8])
    kps = project(ibb_keypoints_3d(extents), R, t, K)
    t_head = t + [0.01, 0, 0]
    poses = variant_poses(Detection(2, None, 0.9, np.zeros(4), R, t_head, kps), extents, K)
    np.testing.assert_allclose(poses["ibb_epnp"][1], t, atol=1e-6)  # EPnP on exact pixels: the true pose
    assert poses["ibb_epnp_r_head_t"][1] is t_head and poses["ibb_rotest_r_head_t"][1] is t_head
    broken = kps.copy()
    broken[0] = np.nan
    poses = variant_poses(Detection(2, None, 0.9, np.zeros(4), R, t_head, broken), extents, K)
    assert poses["ibb_epnp"] == poses["ibb_epnp_r_head_t"] == (None, None)
    assert poses["ibb_rotest_r_head_t"][0] is R and poses["ibb_rotest_r_head_t"][1] is t_head
    assert variant_poses(None, extents, K) == {v: (None, None) for v in VARIANT_LABELS}


def test_eval_reports_a_missing_split(tiny, checkpoint, capsys):
    assert main(["eval", "--data", str(tiny), "--checkpoint", str(checkpoint), "--split", "nope", "--no-progress"]) == 2
    assert "nope" in capsys.readouterr().err


def test_ycbv_facts_agree_with_the_environment_catalogue():
    from ycb_grasp.sim.objects import NAMES, SYMMETRIC_IDS

    assert YCBV_CLASS_NAMES == NAMES
    assert YCBV_SYMMETRIC_IDS == frozenset(SYMMETRIC_IDS)


def test_eval_on_openvino_matches_torch_in_fp32(tiny, checkpoint, tmp_path):
    """The default runtime on the CPU is OpenVINO; in fp32 its BOP rows equal torch's."""
    rows = {}
    for runtime in ("torch", "openvino"):
        out = tmp_path / runtime
        assert main(["eval", "--data", str(tiny), "--checkpoint", str(checkpoint), "--out", str(out), "--no-progress",
                     "--runtime", runtime, "--precision", "fp32"]) == 0
        report = json.loads((out / "results.json").read_text())
        assert report["runtime"] == runtime
        with open(next(out.glob("*.csv"))) as f:
            rows[runtime] = [r for r in csv.DictReader(f)]
    assert [(r["im_id"], r["obj_id"]) for r in rows["openvino"]] == [(r["im_id"], r["obj_id"]) for r in rows["torch"]]
    for a, b in zip(rows["openvino"], rows["torch"]):
        np.testing.assert_allclose(np.array(a["t"].split(), float), np.array(b["t"].split(), float), atol=0.05)  # mm
