"""Grasp-tolerance maps: the offset estimator, a tiny map end to end and its resume, tolerances, predictions."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import ycb_grasp
from ycb_grasp.cli import main
from ycb_grasp.estimators import make_estimator
from ycb_grasp.estimators.offset import OffsetEstimator, apply_error
from ycb_grasp.tools import tolerance, tolerance_cli, tolerance_grid
from ycb_grasp.tools.pose_errors import pose_errors, reduce_symmetric_rotation
from ycb_grasp.tools.records import RECORDS
from ycb_grasp.tools.tolerance_grid import BASELINE, Cell, ToleranceGrid, episode_seed, episode_sign
from ycb_grasp.tools.tolerance_predict import predict_objects, predict_runs, success_probability
from ycb_grasp.tools.tolerance_report import monotone_fit, tolerance_of

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
TINY = dict(objects=("004_sugar_box",), axes=("x", "rz"), magnitudes_mm=(10.0, 40.0), magnitudes_deg=(60.0,),
            episodes_per_cell=2, baseline_episodes=2)


# ---------------------------------------------------------------------- the offset estimator
@pytest.mark.parametrize("axis, magnitude", [("x", 0.01), ("y", -0.02), ("z", 0.03), ("rx", 10.0), ("ry", -25.0),
                                             ("rz", 170.0)])
def test_offset_estimate_differs_from_the_truth_by_exactly_the_requested_error(ycb_root, axis, magnitude):
    env = gym.make(ycb_grasp.ENV_ID, objects=["004_sugar_box", "025_mug", "011_banana"], num_objects=3,
                   camera_size=(160, 120), obs_mode="pose", estimator="offset",
                   estimator_kwargs={"axis": axis, "magnitude": magnitude})
    try:
        env.reset(seed=7, options={"target": "mug"})
        u = env.unwrapped
        T, e = u.target_pose_cam(), u.target_estimate
        dt, dr = pose_errors(T[:3, :3], T[:3, 3], e.R, e.t, u.T_world_cam[:3, :3])
        want_t, want_r = np.zeros(3), np.zeros(3)
        if axis in ("x", "y", "z"):
            want_t["xyz".index(axis)] = magnitude  # table frame, metres
        else:
            want_r["xyz".index(axis[1])] = np.radians(magnitude)  # object frame
        np.testing.assert_allclose(dt, want_t, atol=1e-12)
        np.testing.assert_allclose(dr, want_r, atol=1e-9)
        for other in u.pose_estimates:  # the other objects are exact
            if other.obj_id != u.target_obj_id:
                i = next(int(i) for i in u.active if u.object_models[int(i)].obj_id == other.obj_id)
                np.testing.assert_allclose(other.t, u.object_pose_cam(i)[:3, 3], atol=1e-12)
    finally:
        env.close()


def test_offset_frames_units_labels_and_bad_arguments():
    R_cam_world = Rotation.from_euler("xyz", [120, -10, 35], degrees=True).as_matrix()
    R, t = Rotation.from_euler("xyz", [5, 50, -80], degrees=True).as_matrix(), np.array([0.1, -0.05, 0.9])
    R2, t2 = apply_error(R, t, R_cam_world, "z", 0.02)  # table z = the camera's R_cam_world[:, 2]
    np.testing.assert_allclose(t2 - t, 0.02 * R_cam_world[:, 2])
    np.testing.assert_array_equal(R2, R)
    R3, t3 = apply_error(R, t, R_cam_world, "ry", 30.0)  # about the object's own y: the model y axis stays put
    np.testing.assert_allclose(R3[:, 1], R[:, 1], atol=1e-12)
    np.testing.assert_array_equal(t3, t)
    assert OffsetEstimator.run_label({"axis": "x", "magnitude": 0.01}) == "offset_x_10mm"
    assert OffsetEstimator.run_label({"axis": "rz", "magnitude": -20.0}) == "offset_rz_-20deg"
    assert make_estimator("offset", axis="y", magnitude=0.005).magnitude == 0.005
    for kwargs, match in [({"axis": "w"}, "axis must be one of"), ({"magnitude": 10.0}, "metres"),
                          ({"axis": "rx", "magnitude": 200.0}, "degrees"), ({"magnitude": "a"}, "number")]:
        with pytest.raises(ValueError, match=match):
            OffsetEstimator(**kwargs)


# ---------------------------------------------------------------------- the grid
def test_grid_seeds_signs_cells_and_cli_defaults_agree():
    assert episode_seed(500_000, 14, 0) == 500_013 and episode_seed(500_000, 1, 2) == 500_042
    assert [episode_sign(j) for j in range(4)] == [1, -1, 1, -1]
    grid = ToleranceGrid(**TINY)
    assert grid.cells() == [BASELINE, Cell("x", 10), Cell("x", 40), Cell("rz", 60)]
    assert [c.label for c in grid.cells()] == ["unperturbed", "x_10mm", "x_40mm", "rz_60deg"]
    assert Cell("x", 10).offset(-1) == -0.01 and Cell("rz", 60).offset(1) == 60.0
    assert len(grid.plan()) == 8 and {e.seed for _, e, _ in grid.plan()} == {500_002, 500_023}
    for key, value in [("axes", ("q",)), ("magnitudes_mm", (0.0,)), ("episodes_per_cell", 0)]:
        with pytest.raises(ValueError, match=key if key != "axes" else "axes must"):
            ToleranceGrid(**{**TINY, key: value})
    for name in ("DEFAULT_MAGNITUDES_MM", "DEFAULT_MAGNITUDES_DEG", "DEFAULT_EPISODES_PER_CELL",
                 "DEFAULT_BASELINE_EPISODES", "DEFAULT_SEED"):
        assert getattr(tolerance_cli, name) == getattr(tolerance_grid, name)
    assert tolerance_cli.AXES == tolerance_grid.AXES


# ---------------------------------------------------------------------- a tiny map, resumed
def test_tiny_map_writes_json_markdown_plots_and_resumes_only_missing_episodes(ycb_root, tmp_path, monkeypatch):
    config = tolerance.map_config("grasp", num_objects=(1, 2), camera_size=(160, 120))
    grid = ToleranceGrid(**TINY)
    summary = tolerance.run_map(config, grid, tmp_path, progress=False)
    entry = summary["objects"]["004_sugar_box"]
    assert entry["obj_id"] == 3 and entry["unperturbed"]["episodes"] == 2
    for axis in ("x", "rz"):
        c = entry["axes"][axis]
        assert c["episodes"] == [2] * len(c["magnitudes"]) and c["magnitudes"][0] == 0.0
        assert all(a >= b for a, b in zip(c["fit"], c["fit"][1:]))
        assert c["tolerance"] is None or 0 <= c["tolerance"] <= c["magnitudes"][-1]
    assert json.loads((tmp_path / "tolerance.json").read_text()) == summary
    assert "| 004_sugar_box | " in (tmp_path / "tolerance.md").read_text()
    for png in (tmp_path / "tolerance.png", tmp_path / "curves" / "004_sugar_box.png"):
        assert png.read_bytes()[:8] == PNG_MAGIC
    records = (tmp_path / "cells" / "x_40mm" / RECORDS).read_text().splitlines()
    r = json.loads(records[1])
    assert (r["axis"], r["magnitude"], r["sign"], r["error"], r["estimator"]) == ("x", 40.0, -1, -0.04,
                                                                                    "offset_x_40mm")

    with pytest.raises(ValueError, match="--resume"):
        tolerance.run_map(config, grid, tmp_path, progress=False)
    with pytest.raises(ValueError, match="different run"):
        tolerance.run_map(tolerance.map_config("ee_delta", (1, 2), (160, 120)), grid, tmp_path, resume=True,
                          progress=False)

    # interrupted: one cell lost its last record (half written), another cell was never started
    path = tmp_path / "cells" / "x_40mm" / RECORDS
    path.write_text(records[0] + "\n" + records[1][:20])
    (tmp_path / "cells" / "rz_60deg" / RECORDS).write_text("")
    ran = []
    real = tolerance.map_workers

    def counting(factory, init_args, method, items, **kw):
        ran.extend((c.label, e.index) for c, e, _ in items)
        return real(factory, init_args, method, items, **kw)

    monkeypatch.setattr(tolerance, "map_workers", counting)
    again = tolerance.run_map(config, grid, tmp_path, resume=True, progress=False)
    assert sorted(ran) == [("rz_60deg", 0), ("rz_60deg", 1), ("x_40mm", 1)]
    assert again == summary  # seeded episodes: the same records again
    def without_clock(lines):
        return [{k: v for k, v in json.loads(ln).items() if k != "latency_s"} for ln in lines]

    assert without_clock(path.read_text().splitlines()) == without_clock(records)


# ---------------------------------------------------------------------- tolerance and fit on synthetic curves
def test_tolerance_is_the_interpolated_first_crossing_of_the_monotone_fit():
    mags = [0.0, 5.0, 10.0, 20.0]
    assert tolerance_of(mags, [1.0, 1.0, 0.8, 0.2]) == (pytest.approx(5 + 0.1 / 0.2 * 5), False)  # 0.9 at 7.5 mm
    assert tolerance_of(mags, [1.0, 0.95, 0.92, 0.91]) == (20.0, True)  # never below: censored at the grid's end
    assert tolerance_of(mags, [0.5, 0.5, 0.4, 0.0]) == (pytest.approx(5 + 0.05 / 0.1 * 5), False)  # 90 % of 0.5
    assert tolerance_of(mags, [0.0, 0.0, 0.0, 0.0]) == (None, False)
    fit = monotone_fit([0.9, 1.0, 0.5, None, 0.6], [12, 6, 6, 0, 6])  # pooled where it rises
    assert fit[3] is None and fit[0] == pytest.approx((0.9 * 12 + 6) / 18) == fit[1]
    assert fit[2] == pytest.approx(0.55) == fit[4]


# ---------------------------------------------------------------------- predictions
def _synthetic_map() -> dict:
    lin = {"unit": "mm", "magnitudes": [0.0, 10.0, 20.0], "fit": [0.8, 0.4, 0.0]}  # falls 4 %-points per mm
    flat = {"unit": "deg", "magnitudes": [0.0, 40.0], "fit": [0.8, 0.8]}
    half = {"unit": "deg", "magnitudes": [0.0, 40.0], "fit": [0.8, 0.4]}
    obj = {"obj_id": 14, "unperturbed": {"rate": 0.8}, "axes": {"x": lin, "y": lin, "z": lin, "rx": flat,
                                                              "ry": flat, "rz": half}}
    never = {"obj_id": 3, "unperturbed": {"rate": 0.0}, "axes": {"x": lin}}
    return {"threshold": 0.9, "objects": {"025_mug": obj, "004_sugar_box": never}}


def test_prediction_multiplies_the_per_axis_ratios_of_the_map():
    tmap = _synthetic_map()
    mug = tmap["objects"]["025_mug"]
    assert success_probability(mug, [0, 0, 0], [0, 0, 0]) == pytest.approx(0.8)
    assert success_probability(mug, [-0.005, 0, 0], [0, 0, 0]) == pytest.approx(0.8 * 0.75)  # |e|: sign ignored
    assert success_probability(mug, [0.005, 0.01, 0], [0, 0, np.radians(20)]) == pytest.approx(0.8 * 0.75 * 0.5 * 0.75)
    assert success_probability(mug, [0, 0, 0], [np.radians(90), 0, 0]) == pytest.approx(0.8)  # flat axis
    assert success_probability(mug, [0, 0, 0.05], [0, 0, 0]) == 0.0  # beyond the grid: its last value
    assert success_probability(mug, None, None) == 0.0  # missed
    assert success_probability(tmap["objects"]["004_sugar_box"], [0, 0, 0], [0, 0, 0]) == 0.0

    measured = [{"object": "025_mug", "success": s} for s in (True, True, False, True)] + [
        {"object": "011_banana", "success": True}]
    errors = [{"object": "025_mug", "err_t_table": [0.005, 0, 0], "err_r_obj": [0, 0, 0]},
              {"object": "025_mug", "err_t_table": None, "err_r_obj": None}]
    got = predict_objects(tmap, measured, errors)
    assert got["objects"]["025_mug"] == {"episodes": 4, "measured": 0.75, "predicted": pytest.approx(0.3),
                                         "error_samples": 2}
    assert got["unmapped_objects"] == ["011_banana"] and got["overall"]["difference"] == pytest.approx(-0.45)


def test_symmetric_rotation_errors_are_reduced_to_the_nearest_equivalent():
    flip = Rotation.from_euler("z", 180, degrees=True).as_matrix()
    near_flip = Rotation.from_euler("zx", [175, 3], degrees=True).as_rotvec()
    assert np.degrees(np.linalg.norm(reduce_symmetric_rotation(near_flip, [flip]))) == pytest.approx(
        np.degrees(np.linalg.norm(Rotation.from_euler("zx", [-5, 3], degrees=True).as_rotvec())), abs=1e-6)
    spun = Rotation.from_euler("zx", [77, 4], degrees=True).as_rotvec()  # any turn about z is free for a bowl
    left = reduce_symmetric_rotation(spun, (), [np.array([0.0, 0.0, 1.0])])
    assert np.degrees(np.linalg.norm(left)) == pytest.approx(4.0, abs=1e-6)
    np.testing.assert_allclose(reduce_symmetric_rotation(spun), spun)  # no symmetry: unchanged


def test_predict_runs_reads_records_and_writes_json_markdown_and_scatter(tmp_path, capsys):
    (tmp_path / "map").mkdir()
    (tmp_path / "map" / "tolerance.json").write_text(json.dumps(_synthetic_map()))
    run = tmp_path / "eval" / "someestimator"
    run.mkdir(parents=True)
    recs = [{"object": "025_mug", "seed": i, "success": i % 2 == 0, "err_t_table": [0.002 * i, 0, 0],
             "err_r_obj": [0, 0, 0]} for i in range(4)]
    (run / RECORDS).write_text("".join(json.dumps(r) + "\n" for r in recs))
    result = predict_runs(tmp_path / "map", [run], tmp_path / "pred", progress=False)
    got = result["runs"]["someestimator"]
    assert got["errors_from"] == "records" and got["overall"]["measured"] == 0.5
    assert got["overall"]["predicted"] == pytest.approx(0.8 * np.mean([1 - 0.1 * i for i in range(4)]))
    assert (tmp_path / "pred" / "prediction.png").read_bytes()[:8] == PNG_MAGIC
    assert "| someestimator | records | 4 | 50.0 |" in (tmp_path / "pred" / "prediction.md").read_text()

    (run / RECORDS).write_text(json.dumps({"object": "025_mug", "seed": 0, "success": True}) + "\n")
    assert main(["tolerance", "--out", str(tmp_path / "map"), "--predict", str(run)]) == 2
    assert "--replay" in capsys.readouterr().err
    assert main(["tolerance", "--out", str(tmp_path / "map"), "--predict", str(run), "--dataset", "x"]) == 2
    assert "--dataset only applies with --errors-csv" in capsys.readouterr().err
    assert main(["tolerance", "--out", str(tmp_path / "map"), "--replay"]) == 2
    assert "--replay only applies with --predict" in capsys.readouterr().err


def test_held_out_errors_from_a_bop_csv_are_in_the_table_and_object_frames(ycb_root, tmp_path):
    """A rendered dataset and a results CSV of known errors: the CSV route recovers them, best score first."""
    from yolopose.data.bop import BopDataset
    from yolopose.data.bop_results import PoseEstimate, write_bop_csv
    from ycb_grasp.tools.heldout_errors import csv_errors

    data = tmp_path / "data"
    assert main(["render-dataset", "--out", str(data), "--images", "2", "--split", "test", "--seed", "3",
                 "--objects", "004_sugar_box", "025_mug", "--num-objects", "2", "2", "--camera-size", "160", "120",
                 "--no-progress"]) == 0
    errors = {"004_sugar_box": ("y", 0.015), "025_mug": ("rx", -30.0)}
    rows, want = [], []
    for sample in BopDataset(data, "test"):
        cams = json.loads((data / "test" / f"{sample.scene_id:06d}" / "scene_camera.json").read_text())
        R_cam_world = np.array(cams[str(sample.im_id)]["cam_R_w2c"]).reshape(3, 3)
        for obj in sample.objects:
            name = ("004_sugar_box", "025_mug")[obj.obj_id != 3]
            if sample.im_id == 1 and name == "025_mug":
                want.append((name, None))  # not estimated: a miss
                continue
            axis, mag = errors[name]
            R, t = apply_error(obj.R, obj.t, R_cam_world, axis, mag)
            rows.append(PoseEstimate(sample.scene_id, sample.im_id, obj.obj_id, 0.9, R, t, 0.1))
            rows.append(PoseEstimate(sample.scene_id, sample.im_id, obj.obj_id, 0.5, obj.R, obj.t + 0.3, 0.1))
            want.append((name, (axis, mag)))
    csv = write_bop_csv(tmp_path / "est.csv", rows)
    got = csv_errors(csv, data, "test")
    assert len(got) == len(want) == 4
    for rec, (name, err) in zip(got, want):
        assert rec["object"] == name
        if err is None:
            assert rec["err_t_table"] is None and rec["err_r_obj"] is None
            continue
        axis, mag = err
        t, r = np.zeros(3), np.zeros(3)
        if axis == "y":
            t[1] = mag
        else:
            r[0] = np.radians(mag)
        np.testing.assert_allclose(rec["err_t_table"], t, atol=2e-6)  # the CSV keeps micrometres
        np.testing.assert_allclose(rec["err_r_obj"], r, atol=1e-5)
    assert all(r["err_t_table"] is None for r in csv_errors(csv, data, "test", score_threshold=0.95))

    cam_file = data / "test" / "000000" / "scene_camera.json"
    cams = json.loads(cam_file.read_text())
    for entry in cams.values():
        del entry["cam_R_w2c"]
    cam_file.write_text(json.dumps(cams))
    with pytest.raises(ValueError, match="cam_R_w2c"):
        csv_errors(csv, data, "test")
