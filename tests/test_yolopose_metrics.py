"""ADD / ADD-S / ADD(-S), the YCB-Video AUC (VOCap) and the per-class table, against hand-computed values."""

import json
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from yolopose.geometry.metrics import PoseEvaluator, add, add_s, recall_below, short_name, vocap_auc

I3 = np.eye(3)


def cylinder_points(radius: float = 0.04, height: float = 0.1, n_angles: int = 72, n_heights: int = 11) -> np.ndarray:
    """(n_angles * n_heights, 3) points on a cylinder about z, every 360/n_angles degrees."""
    a, z = np.meshgrid(np.arange(n_angles) * 2 * np.pi / n_angles, np.linspace(-height / 2, height / 2, n_heights))
    return np.stack([radius * np.cos(a.ravel()), radius * np.sin(a.ravel()), z.ravel()], axis=1)


def test_identity_gives_zero():
    pts = np.random.default_rng(0).uniform(-0.05, 0.05, (300, 3))
    R, t = Rotation.random(random_state=0).as_matrix(), np.array([0.1, 0.0, 0.7])
    assert add(pts, R, t, R, t) == 0.0
    assert add_s(pts, R, t, R, t) == 0.0


def test_pure_translation():
    pts = np.random.default_rng(1).uniform(-0.05, 0.05, (500, 3))
    dt = np.array([0.003, -0.004, 0.012])  # |dt| = 0.013 m
    t = np.array([0.0, 0.0, 0.8])
    assert add(pts, I3, t, I3, t + dt) == pytest.approx(0.013, abs=1e-12)
    assert add_s(pts, I3, t, I3, t + dt) <= add(pts, I3, t, I3, t + dt)
    # far shift: every nearest neighbour is at least |dt| - diameter away (cube of side 0.1 m)
    far = np.array([1.0, 0.0, 0.0])
    assert 1.0 - 0.1 * math.sqrt(3) <= add_s(pts, I3, t, I3, t + far) < add(pts, I3, t, I3, t + far) == pytest.approx(1.0)


def test_symmetric_object_rotated_about_its_axis():
    pts = cylinder_points()
    R = Rotation.from_euler("z", 45, degrees=True).as_matrix()  # a multiple of the 5 degree sampling
    t = np.array([0.0, 0.05, 0.9])
    assert add_s(pts, I3, t, R, t) < 1e-12
    # every point moves along a 45 degree chord of its circle: 2 r sin(22.5 deg)
    assert add(pts, I3, t, R, t) == pytest.approx(2 * 0.04 * math.sin(math.radians(22.5)), rel=1e-9)
    box = np.random.default_rng(2).uniform(-1, 1, (200, 3)) * [0.03, 0.02, 0.05]
    box = np.concatenate([box, box * [-1, -1, 1]])  # invariant under 180 degrees about z
    R180 = Rotation.from_euler("z", 180, degrees=True).as_matrix()
    assert add_s(box, I3, t, R180, t) < 1e-12 < 0.01 < add(box, I3, t, R180, t)


def test_ycb_bowl_rotated_about_its_axis(ycb_root):
    from ycb_grasp.sim.objects import load_model

    bowl = load_model("024_bowl", ycb_root)
    ev = PoseEvaluator.from_object_models({13: bowl}, n_points=1500)
    t = np.array([0.0, 0.0, 0.8])
    e_add, e_adds = ev.add(13, I3, t, Rotation.from_euler("z", 40, degrees=True).as_matrix(), t)
    assert e_adds < 0.004 and e_add > 0.03
    row = ev.table().rows[0]
    assert row.label == "bowl*" and row.auc_add_or_s == row.auc_add_s > 90


def test_vocap_auc_hand_computed():
    # sorted: 0.02, 0.05, inf (0.2 > 0.1), inf; accuracy 1/4, 2/4, ...
    # rec = [0, .02, .05, .1], prec = [0, .25, .5, .5]: (.02*.25 + .03*.5 + .05*.5) / .1 = 0.45
    assert vocap_auc([0.05, math.inf, 0.02, 0.2]) == pytest.approx(45.0)
    # ties: rec = [0, .01, .01, .1], prec = [0, .5, 1, 1]; the toolbox keeps the first of equal rec values' steps
    assert vocap_auc([0.01, 0.01]) == pytest.approx((0.01 * 0.5 + 0.09 * 1.0) / 0.1 * 100)
    assert vocap_auc([0.0, 0.0, 0.0]) == pytest.approx(100.0)
    assert vocap_auc([0.1]) == pytest.approx(100.0)  # exactly at the threshold is kept
    assert vocap_auc([math.inf, 0.5]) == 0.0
    # a uniform spread of errors over [0, 0.1] approaches the area of the line y = x / 0.1, 50
    assert vocap_auc(np.linspace(0, 0.1, 10001)[1:]) == pytest.approx(50.0, abs=0.01)
    with pytest.raises(ValueError, match="empty"):
        vocap_auc([])
    with pytest.raises(ValueError, match="NaN"):
        vocap_auc([0.01, float("nan")])


def test_recall_below():
    assert recall_below([0.001, 0.02, math.inf, 0.009], 0.01) == 50.0


def test_evaluator_table_missed_detections_and_mean():
    rng = np.random.default_rng(3)
    pts = {1: rng.uniform(-0.05, 0.05, (100, 3)), 2: cylinder_points(), 3: rng.uniform(-0.02, 0.02, (50, 3))}
    ev = PoseEvaluator(pts, {1: 0.2, 2: 0.12, 3: 0.07}, symmetric_ids=[2],
                       names={1: "002_master_chef_can", 2: "024_bowl"})
    t = np.array([0.0, 0.0, 1.0])
    ev.add(1, I3, t, I3, t + [0.01, 0, 0])  # ADD 0.01 < 0.1 d = 0.02
    ev.add(1, I3, t, None, None)  # missed: infinite error
    R45 = Rotation.from_euler("z", 45, degrees=True).as_matrix()
    ev.add(2, I3, t, R45, t)  # symmetric: ADD-S 0, ADD 0.0306 > 0.1 d = 0.012
    table = ev.table()
    c1, c2, c3 = table.rows
    assert (c1.label, c2.label, c3.label) == ("master_chef_can", "bowl*", "obj_3")
    # class 1, errors [0.01, inf]: rec [0, .01, .1], prec [0, .5, .5] -> 50
    assert c1.auc_add_s == c1.auc_add_or_s == pytest.approx(50.0) and c1.add_or_s_01d == 50.0
    assert c2.auc_add_s == pytest.approx(100.0) and c2.auc_add_or_s == c2.auc_add_s and c2.add_or_s_01d == 100.0
    assert ev.add_or_s(2)[0] < 1e-12 < 0.03 < ev.errors[2][0][0]
    assert c3.count == 0 and c3.auc_add_s is None
    mean = table.mean()
    assert mean["auc_add_s"] == pytest.approx(75.0) and mean["add_or_s_01d"] == pytest.approx(75.0)
    data = json.loads(json.dumps(table.to_dict()))
    assert data["classes"][1]["name"] == "bowl*" and data["mean"]["auc_add_or_s"] == pytest.approx(75.0)
    md = table.to_markdown().splitlines()
    assert md[0] == "| Object | AUC ADD-S | AUC ADD(-S) | ADD(-S) 0.1d | N |"
    assert md[2] == "| master_chef_can | 50.0 | 50.0 | 50.0 | 2 |"
    assert md[4] == "| obj_3 | - | - | - | 0 |" and md[-1] == "| MEAN | 75.0 | 75.0 | 75.0 | 3 |"


def test_evaluator_errors():
    ev = PoseEvaluator({1: np.zeros((4, 3))}, {1: 0.1}, [])
    with pytest.raises(KeyError, match="obj_id 5"):
        ev.add(5, I3, np.zeros(3), I3, np.zeros(3))
    with pytest.raises(ValueError, match="both"):
        ev.add(1, I3, np.zeros(3), I3, None)
    with pytest.raises(ValueError, match="diameters missing"):
        PoseEvaluator({1: np.zeros((4, 3))}, {}, [])
    assert short_name("052_extra_large_clamp") == "extra_large_clamp"
