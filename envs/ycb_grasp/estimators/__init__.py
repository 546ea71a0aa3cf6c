"""Pose estimators for ``YCBGraspEnv(obs_mode="pose")`` and ``ycb-grasp evaluate``.

``make_estimator(name, **kwargs)`` builds any registered estimator
(:mod:`ycb_grasp.estimators.registry`: the entry-point group ``ycb_grasp.estimators``, which
third-party packages extend); the built-ins are

* ``"oracle"``: ground truth (:class:`OracleEstimator`);
* ``"noisy"``: ground truth + noise and misses (:class:`NoisyEstimator`; ``sigma_t`` m,
  ``sigma_r`` deg, ``miss_rate``, ``seed``);
* ``"offset"``: ground truth with one fixed error on the target (:class:`OffsetEstimator`; ``axis``
  x/y/z in the table frame or rx/ry/rz in the object frame, ``magnitude`` m or deg);
* ``"yolopose"``: a YOLOPose checkpoint, RotEst rotation + head translation
  (:class:`YOLOPoseEstimator`; ``checkpoint``, ``score_threshold``, ``device``);
* ``"yolopose-epnp"``: the same network, R and t from EPnP on its keypoints.

The YOLOPose estimators import torch only when built.
"""

from __future__ import annotations

from ycb_grasp.estimators.base import Estimate, GroundTruthEstimator, PoseEstimator, check_batch, check_inputs
from ycb_grasp.estimators.noisy import NoisyEstimator
from ycb_grasp.estimators.offset import OffsetEstimator
from ycb_grasp.estimators.oracle import OracleEstimator
from ycb_grasp.estimators.registry import (BUILTIN_ESTIMATORS, ENTRY_POINT_GROUP, estimator_factory, estimator_names,
                                           make_estimator, run_label)

ESTIMATORS = BUILTIN_ESTIMATORS  # the built-in names; estimator_names() lists plugins too


__all__ = ["BUILTIN_ESTIMATORS", "ENTRY_POINT_GROUP", "ESTIMATORS", "Estimate", "estimator_factory", "estimator_names",
           "run_label", "GroundTruthEstimator", "NoisyEstimator", "OffsetEstimator", "OracleEstimator", "PoseEstimator",
           "check_batch", "check_inputs", "make_estimator"]
