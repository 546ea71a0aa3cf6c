"""Pose estimators for ``YCBGraspEnv(obs_mode="pose")`` and ``ycb-grasp evaluate``.

``make_estimator(name, **kwargs)`` builds one of :data:`ESTIMATORS`:

* ``"oracle"``: ground truth (:class:`OracleEstimator`);
* ``"noisy"``: ground truth + noise and misses (:class:`NoisyEstimator`; ``sigma_t`` m,
  ``sigma_r`` deg, ``miss_rate``, ``seed``);
* ``"yolopose"``: a YOLOPose checkpoint, RotEst rotation + head translation
  (:class:`YOLOPoseEstimator`; ``checkpoint``, ``score_threshold``, ``device``);
* ``"yolopose-epnp"``: the same network, R and t from EPnP on its keypoints.

The YOLOPose estimators import torch only when built.
"""

from __future__ import annotations

import inspect
from typing import Any

from ycb_grasp.estimators.base import Estimate, GroundTruthEstimator, PoseEstimator, check_inputs
from ycb_grasp.estimators.noisy import NoisyEstimator
from ycb_grasp.estimators.oracle import OracleEstimator

ESTIMATORS = ("oracle", "noisy", "yolopose", "yolopose-epnp")


def make_estimator(name: str, **kwargs: Any) -> PoseEstimator:
    """Build the estimator ``name`` (one of :data:`ESTIMATORS`) with its keyword arguments.

    Raises:
        ValueError: for an unknown name, or arguments the estimator does not take.
        FileNotFoundError: for the YOLOPose estimators when the checkpoint is missing.
    """
    if name == "oracle":
        cls, extra = OracleEstimator, {}
    elif name == "noisy":
        cls, extra = NoisyEstimator, {}
    elif name in ("yolopose", "yolopose-epnp"):
        from ycb_grasp.estimators.learned import YOLOPoseEstimator

        if "pose" in kwargs:
            raise ValueError(f"estimator {name!r} fixes pose=; pick 'yolopose' (RotEst) or 'yolopose-epnp' (EPnP)")
        cls, extra = YOLOPoseEstimator, {"pose": "rotest" if name == "yolopose" else "epnp"}
    else:
        raise ValueError(f"unknown estimator {name!r}; choose one of {list(ESTIMATORS)} or pass a PoseEstimator instance")
    try:
        inspect.signature(cls).bind(**kwargs, **extra)
    except TypeError as err:
        accepted = [p for p in inspect.signature(cls).parameters if p not in extra]
        raise ValueError(f"bad arguments for estimator {name!r} ({err}); it takes {accepted}") from err
    return cls(**kwargs, **extra)


__all__ = ["ESTIMATORS", "Estimate", "GroundTruthEstimator", "NoisyEstimator", "OracleEstimator", "PoseEstimator",
           "check_inputs", "make_estimator"]
