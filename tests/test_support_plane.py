"""Support-plane refinement: estimates that stand on the table are moved along the viewing ray onto it."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ycb_grasp.estimators.support_plane import lowest_point_height, refine_on_plane

BOX = np.array([[x, y, z] for x in (-0.05, 0.05) for y in (-0.03, 0.03) for z in (-0.1, 0.1)])  # model frame, m


def _camera(tilt_deg: float = 25.0, height: float = 0.8) -> np.ndarray:
    """Camera -> world: 0.8 m above the table, looking down, tilted from vertical (OpenCV axes)."""
    down = Rotation.from_euler("x", 180 - tilt_deg, degrees=True).as_matrix()  # camera z points down-forward
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = down, [0.0, -0.35, height]
    return T


def _resting_pose(T_world_cam: np.ndarray, yaw: float, table: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """A box standing upright on the table, as (R, t) in the camera frame."""
    R_world = Rotation.from_euler("z", yaw).as_matrix()
    p_world = np.array([0.02, 0.0, table + 0.1])
    T_cam_world = np.linalg.inv(T_world_cam)
    return T_cam_world[:3, :3] @ R_world, T_cam_world[:3, :3] @ p_world + T_cam_world[:3, 3]


@pytest.mark.parametrize("depth_error", [-0.03, -0.01, 0.02, 0.035])
def test_depth_error_along_the_ray_is_removed(depth_error):
    T = _camera()
    R, t = _resting_pose(T, yaw=0.4)
    assert lowest_point_height(R, t, BOX, T) == pytest.approx(0.0, abs=1e-12)
    wrong = t * (1 + depth_error / np.linalg.norm(t))  # same pixel, wrong depth
    fixed = refine_on_plane(R, wrong, BOX, T, table_height=0.0)
    np.testing.assert_allclose(fixed, t, atol=1e-9)
    np.testing.assert_allclose(fixed / np.linalg.norm(fixed), wrong / np.linalg.norm(wrong), atol=1e-12)  # same ray


def test_objects_far_from_the_plane_are_left_alone():
    T = _camera()
    R, t = _resting_pose(T, yaw=0.0, table=0.08)  # standing on something 8 cm high
    np.testing.assert_array_equal(refine_on_plane(R, t, BOX, T, table_height=0.0, max_gap=0.04), t)
    assert not np.allclose(refine_on_plane(R, t, BOX, T, table_height=0.0, max_gap=0.1), t)


def test_estimator_without_calibration_says_how_to_fix_it():
    from ycb_grasp.estimators.learned import YOLOPoseEstimator

    est = YOLOPoseEstimator.__new__(YOLOPoseEstimator)  # the check runs before the network
    est._env, est._plane, est.support_plane = None, None, True
    with pytest.raises(ValueError, match="set_support_plane"):
        est._calibration()
    est.set_support_plane(_camera(), 0.0)
    T, h = est._calibration()
    assert T.shape == (4, 4) and h == 0.0


def test_looks_of_another_camera_get_their_own_gap():
    """The wrist camera's looks (estimated under ``view``) are put back from farther than the fixed camera's."""
    from ycb_grasp.estimators.learned import YOLOPoseEstimator
    from ycb_grasp.estimators.support_plane import DEFAULT_MAX_GAP, DEFAULT_VIEW_MAX_GAP

    est = YOLOPoseEstimator.__new__(YOLOPoseEstimator)  # the planes are chosen without the network
    est._env, est._plane, est.support_plane = None, None, True
    est.max_plane_gap, est.view_plane_gap = DEFAULT_MAX_GAP, DEFAULT_VIEW_MAX_GAP
    fixed, wrist = _camera(), _camera(tilt_deg=0.0, height=0.3)
    est.set_support_plane(fixed, 0.0)
    T, h, gap = est._plane_for(None)
    np.testing.assert_array_equal(T, fixed)
    assert (h, gap) == (0.0, DEFAULT_MAX_GAP)
    T, h, gap = est._plane_for(wrist)
    np.testing.assert_array_equal(T, wrist)
    assert (h, gap) == (0.0, DEFAULT_VIEW_MAX_GAP) and DEFAULT_VIEW_MAX_GAP > DEFAULT_MAX_GAP
    assert est._plane_for(None)[2] == DEFAULT_MAX_GAP  # the view ends with the block
    assert YOLOPoseEstimator.run_label({"view_plane_gap": 0.06, "max_plane_gap": DEFAULT_MAX_GAP}) == "yolopose-vgap0.06"
