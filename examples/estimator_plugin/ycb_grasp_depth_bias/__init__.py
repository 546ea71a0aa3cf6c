"""``depth-biased-oracle``: ground-truth poses moved ``bias`` metres along their viewing rays.

An example of the ycb-grasp estimator contract (:class:`ycb_grasp.estimators.PoseEstimator`):

* ``name``: the registry name; ``run_label(kwargs)``: the results folder of a run;
* ``uses_ground_truth = True`` and ``bind(env)``: it reads the simulator (a learned estimator
  would leave both alone and use only ``rgb`` and ``K``);
* ``estimate(rgb, K)``: a list of :class:`ycb_grasp.estimators.Estimate` (obj_id, score, R, t) in
  the OpenCV camera frame, metres.
"""

from __future__ import annotations

import numpy as np

from ycb_grasp.estimators import Estimate, GroundTruthEstimator, check_inputs


class DepthBiasedOracle(GroundTruthEstimator):
    """True rotations; translations moved ``bias`` m further along the camera ray (negative: closer)."""

    name = "depth-biased-oracle"

    def __init__(self, bias: float = 0.01) -> None:
        super().__init__()
        if not np.isfinite(bias) or abs(bias) > 0.5:
            raise ValueError(f"bias must be a distance in metres within +-0.5, got {bias}")
        self.bias = float(bias)

    @classmethod
    def run_label(cls, kwargs: dict) -> str:
        return f"{cls.name}_{1000 * kwargs.get('bias', 0.01):g}mm"

    def estimate(self, rgb: np.ndarray, K: np.ndarray) -> list[Estimate]:
        check_inputs(rgb, K)
        out = []
        for e in self.ground_truth():
            ray = e.t / np.linalg.norm(e.t)
            out.append(Estimate(e.obj_id, e.score, e.R, e.t + self.bias * ray))
        return out
