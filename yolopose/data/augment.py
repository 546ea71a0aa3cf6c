"""Photometric augmentation of training images (colour jitter, Gaussian blur, Gaussian noise).

Only the pixel values change, never the geometry: a crop, flip or scale would change the
intrinsics ``K`` and the poses, so it is not done here. Every random draw comes from the
``numpy.random.Generator`` the caller passes in, so one (seed, draw) pair always gives the same
image, whichever DataLoader worker computes it.

Images are float32 RGB in [0, 1], shape (H, W, 3).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class AugmentConfig:
    """Strengths of the photometric augmentation; a factor ``f`` is drawn from [1 - f, 1 + f].

    Attributes:
        brightness, contrast, saturation: jitter factors (torchvision ColorJitter semantics).
        hue: maximum hue shift as a fraction of the colour circle (0.5 = 180 degrees).
        blur_prob: probability of a Gaussian blur with sigma in ``blur_sigma`` (pixels).
        noise_prob: probability of additive Gaussian noise with std in ``noise_std`` (of 1.0).
    """

    brightness: float = 0.3
    contrast: float = 0.3
    saturation: float = 0.3
    hue: float = 0.03
    blur_prob: float = 0.3
    blur_sigma: tuple[float, float] = (0.3, 1.5)
    noise_prob: float = 0.5
    noise_std: tuple[float, float] = (0.0, 0.03)

    def __post_init__(self) -> None:
        for name in ("brightness", "contrast", "saturation"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"AugmentConfig.{name} must be in [0, 1), got {getattr(self, name)}")
        if not 0.0 <= self.hue <= 0.5:
            raise ValueError(f"AugmentConfig.hue must be in [0, 0.5], got {self.hue}")
        for name in ("blur_prob", "noise_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"AugmentConfig.{name} must be a probability, got {getattr(self, name)}")


def _gray(image: np.ndarray) -> np.ndarray:
    """(H, W, 3) RGB -> (H, W, 1) luma (ITU-R 601, as torchvision)."""
    return (image @ np.array([0.299, 0.587, 0.114], dtype=np.float32))[..., None]


def _shift_hue(image: np.ndarray, shift: float) -> np.ndarray:
    hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV)  # float32: H in [0, 360)
    hsv[..., 0] = np.mod(hsv[..., 0] + 360.0 * shift, 360.0)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)


class PhotometricAugment:
    """Callable ``(image, rng) -> image`` applying the jitter in a fixed order, then blur and noise."""

    def __init__(self, config: AugmentConfig | None = None) -> None:
        self.config = config or AugmentConfig()

    def __call__(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        if image.dtype != np.float32 or image.ndim != 3 or image.shape[2] != 3:
            raise ValueError(f"expected a float32 (H, W, 3) RGB image in [0, 1], got {image.dtype} {image.shape}")
        c = self.config
        out = image * np.float32(rng.uniform(1 - c.brightness, 1 + c.brightness))
        mean = _gray(out).mean()
        out = (out - mean) * np.float32(rng.uniform(1 - c.contrast, 1 + c.contrast)) + mean
        gray = _gray(out)
        out = (out - gray) * np.float32(rng.uniform(1 - c.saturation, 1 + c.saturation)) + gray
        out = np.clip(out, 0.0, 1.0, dtype=np.float32)
        out = _shift_hue(out, float(rng.uniform(-c.hue, c.hue)))
        if rng.random() < c.blur_prob:
            out = cv2.GaussianBlur(out, (0, 0), sigmaX=float(rng.uniform(*c.blur_sigma)))
        if rng.random() < c.noise_prob:
            out = out + rng.normal(0.0, rng.uniform(*c.noise_std), size=out.shape).astype(np.float32)
        return np.clip(out, 0.0, 1.0, dtype=np.float32)
