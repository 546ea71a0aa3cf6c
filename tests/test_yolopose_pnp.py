"""RANSAC EPnP on IBB keypoints and the ablation variants (paper Table 3)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from yolopose.geometry.keypoints import ibb_keypoints_3d, project
from yolopose.geometry.pnp import VARIANTS, PnPError, keypoints_to_pixels, pose_for_variant, solve_ibb_epnp

K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
EXTENTS = np.array([0.09, 0.16, 0.21])


def rot_err_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return float(np.degrees(Rotation.from_matrix(Ra.T @ Rb).magnitude()))


def random_poses(n: int, seed: int):
    rng = np.random.default_rng(seed)
    for i in range(n):
        R = Rotation.random(random_state=seed * 100 + i).as_matrix()
        yield R, np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(0.5, 1.2)])


def test_epnp_recovers_pose_from_exact_keypoints():
    for R, t in random_poses(10, seed=0):
        res = solve_ibb_epnp(project(ibb_keypoints_3d(EXTENTS), R, t, K), EXTENTS, K)
        assert np.abs(res.R - R).max() < 1e-6 and np.abs(res.t - t).max() < 1e-6
        assert len(res.inliers) == 32


def test_epnp_with_pixel_noise_and_outliers():
    rng = np.random.default_rng(1)
    for R, t in random_poses(10, seed=1):
        kp = project(ibb_keypoints_3d(EXTENTS), R, t, K) + rng.normal(0, 1.0, (32, 2))  # 1 px noise
        kp[:3] += rng.uniform(40, 80, (3, 2))  # three gross outliers, rejected by RANSAC
        res = solve_ibb_epnp(kp, EXTENTS, K)
        assert rot_err_deg(res.R, R) < 3.0 and np.linalg.norm(res.t - t) < 0.02
        assert not set(res.inliers.tolist()) & {0, 1, 2}


def test_variants():
    R, t = next(random_poses(1, seed=2))
    hw = (480, 640)
    kp_norm = project(ibb_keypoints_3d(EXTENTS), R, t, K) / np.array([640.0, 480.0])
    kp = keypoints_to_pixels(kp_norm, hw)
    R_rotest = Rotation.from_rotvec([0.1, 0, 0]).as_matrix() @ R  # RotEst off by 5.7 degrees
    t_head = t + np.array([0.01, 0, 0])  # head off by 1 cm
    poses = {v: pose_for_variant(v, kp, EXTENTS, K, R_rotest, t_head) for v in VARIANTS}
    R_pnp, t_pnp = poses["ibb_epnp"]
    assert np.abs(R_pnp - R).max() < 1e-6 and np.abs(t_pnp - t).max() < 1e-6
    assert np.abs(poses["ibb_epnp_r_head_t"][0] - R).max() < 1e-6
    assert np.array_equal(poses["ibb_epnp_r_head_t"][1], t_head)
    assert np.array_equal(poses["ibb_rotest_r_head_t"][0], R_rotest)
    assert np.array_equal(poses["ibb_rotest_r_head_t"][1], t_head)
    with pytest.raises(ValueError, match="unknown PnP variant"):
        pose_for_variant("fps_epnp", kp, EXTENTS, K, R_rotest, t_head)


def test_failures_raise_clear_errors():
    R, t = next(random_poses(1, seed=3))
    kp = project(ibb_keypoints_3d(EXTENTS), R, t, K)
    bad = kp.copy()
    bad[5] = np.nan
    with pytest.raises(PnPError, match="NaN"):
        solve_ibb_epnp(bad, EXTENTS, K)
    collapsed = np.random.default_rng(0).uniform(0, 640, (32, 2))  # no consistent pose: too few inliers
    with pytest.raises(PnPError, match="no pose"):
        solve_ibb_epnp(collapsed, EXTENTS, K)
    with pytest.raises(ValueError, match=r"\(32, 2\)"):
        solve_ibb_epnp(kp[:8], EXTENTS, K)
