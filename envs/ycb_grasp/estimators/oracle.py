"""``oracle``: the exact poses of the spawned objects (the upper bound of any estimator)."""

from __future__ import annotations

import numpy as np

from ycb_grasp.estimators.base import Estimate, GroundTruthEstimator, check_inputs


class OracleEstimator(GroundTruthEstimator):
    """Returns the ground-truth pose (score 1) of every spawned object, whatever the image shows.

    Occluded or partly visible objects are returned too: the oracle is the reference that
    separates pose errors from grasping failures.
    """

    name = "oracle"

    def estimate(self, rgb: np.ndarray, K: np.ndarray) -> list[Estimate]:
        check_inputs(rgb, K)
        return self.ground_truth()
