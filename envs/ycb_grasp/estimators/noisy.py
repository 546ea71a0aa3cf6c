"""``noisy``: ground truth plus seeded Gaussian pose noise and random misses.

For every spawned object, independently:

* it is missed (left out) with probability ``miss_rate``;
* ``t`` gets isotropic Gaussian noise, ``N(0, sigma_t^2)`` per camera axis (metres), so the
  translation error norm has mean ``2 sqrt(2 / pi) sigma_t`` (a Maxwell distribution);
* ``R`` is turned by ``R_noise @ R`` with ``R_noise`` a rotation about a uniformly random
  axis by an angle ``N(0, sigma_r^2)`` (degrees), so the rotation error angle is
  ``|N(0, sigma_r^2)|``: mean ``sqrt(2 / pi) sigma_r``, RMS ``sigma_r``.

The draws are the same standard-normal numbers whatever the sigmas and the miss rate are (each
object always consumes one uniform, three normals for ``t`` and four for the rotation), so a
sweep over noise levels with the same seeds scales the same error directions. An episode's
stream is seeded from ``(seed, episode seed)`` under its own spawn key, so it is never the
stream the env draws that episode's (or any other episode's) scene from: numpy seeds
``[s, 0]`` exactly like ``s``, the env's ``np_random(s)``. Under a view
(:meth:`~ycb_grasp.estimators.base.PoseEstimator.view`, e.g. the wrist camera) the noise is added in
that camera's frame, with the next draws of the episode's stream (fresh noise for a second look).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ycb_grasp.estimators.base import Estimate, GroundTruthEstimator, check_inputs
from ycb_grasp.plugins import Option, kwargs_with_defaults

MAX_SIGMA_R_DEG = 60.0  # beyond this the folded angle |N| > 180 deg would be common
NOISE_STREAM_KEY = 0x6E6F6973  # "nois": spawn key of the per-episode noise streams


class NoisyEstimator(GroundTruthEstimator):
    """Ground truth corrupted by pose noise and misses (see the module docstring).

    Args:
        sigma_t: translation noise per camera axis, metres (>= 0).
        sigma_r: rotation noise angle, degrees (0..60), about a random axis.
        miss_rate: probability in [0, 1] that an object is not returned.
        seed: seed of the estimator's own generator; :meth:`reset` with an episode seed
            reseeds it from ``(seed, episode_seed)``.
    """

    name = "noisy"

    cli_options = (
        Option("--noise-t", "sigma_t", "translation noise sigma per axis, metres", float, "M"),
        Option("--noise-r", "sigma_r", "rotation noise sigma, degrees", float, "DEG"),
        Option("--miss", "miss_rate", "probability that an object is missed", float, "P"),
        Option("--noise-seed", "seed", "seed of the noise", int, "S"),
    )
    sweep_argument = "sigma_t"

    @classmethod
    def run_kwargs(cls, kwargs: dict) -> dict:
        """Every noise setting, defaults filled in: the label and ``run.json`` name all of them."""
        return kwargs_with_defaults(cls, kwargs)

    @classmethod
    def run_label(cls, kwargs: dict) -> str:
        """Run name naming every noise setting (``kwargs`` holds all of them, defaults filled in)."""
        return f"noisy_t{kwargs['sigma_t'] * 1000:g}mm_r{kwargs['sigma_r']:g}deg_m{kwargs['miss_rate']:g}"

    def __init__(self, sigma_t: float = 0.01, sigma_r: float = 5.0, miss_rate: float = 0.0, seed: int = 0) -> None:
        super().__init__()
        if not (np.isfinite(sigma_t) and sigma_t >= 0):
            raise ValueError(f"sigma_t must be a finite translation noise >= 0 in metres, got {sigma_t}")
        if not (np.isfinite(sigma_r) and 0 <= sigma_r <= MAX_SIGMA_R_DEG):
            raise ValueError(f"sigma_r must be a rotation noise in degrees within [0, {MAX_SIGMA_R_DEG}], got {sigma_r}")
        if not 0.0 <= miss_rate <= 1.0:
            raise ValueError(f"miss_rate must be a probability in [0, 1], got {miss_rate}")
        if int(seed) != seed or seed < 0:
            raise ValueError(f"seed must be an integer >= 0 (the noise seed), got {seed}")
        self.sigma_t, self.sigma_r, self.miss_rate = float(sigma_t), float(sigma_r), float(miss_rate)
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self.rng = np.random.default_rng(np.random.SeedSequence([self.seed, int(seed)],
                                                                    spawn_key=(NOISE_STREAM_KEY,)))

    def corrupt(self, truth: Estimate) -> Estimate | None:
        """One noisy copy of an exact pose, or None when it is missed."""
        u = self.rng.random()
        dt = self.rng.normal(size=3) * self.sigma_t  # (3,) metres
        axis = self.rng.normal(size=3)
        angle = np.deg2rad(self.rng.normal() * self.sigma_r)
        if u < self.miss_rate:
            return None
        R_noise = Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix()
        return Estimate(truth.obj_id, 1.0, R_noise @ truth.R, truth.t + dt)

    def estimate(self, rgb: np.ndarray, K: np.ndarray) -> list[Estimate]:
        check_inputs(rgb, K)
        return [e for e in map(self.corrupt, self.ground_truth()) if e is not None]
