"""Photometric augmentation of training images (colour jitter, Gaussian blur, Gaussian noise).

Only the pixel values change, never the geometry: a crop, flip or scale would change the
intrinsics ``K`` and the poses, so it is not done here. Every random draw comes from the
``numpy.random.Generator`` the caller passes in, so one (seed, draw) pair always gives the same
image, whichever DataLoader worker computes it.

Images are float32 RGB in [0, 1], shape (H, W, 3). Training augments the image after it is
resized to the network input (4x fewer pixels than the 640x480 camera image at 320x240, ~6x less
time, measured): ``pixel_scale`` (network pixels per camera pixel) then scales the blur sigma
and the noise std, so the result matches augmenting the camera image before the resize in
distribution (an area resize by ``f`` averages 1/f^2 pixels: independent noise shrinks by ``f``).
Brightness, contrast and saturation are one 3 x 3 colour transform (they are linear until the
clip that follows them).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch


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


LUMA = np.array([0.299, 0.587, 0.114], dtype=np.float32)  # ITU-R 601 weights, as torchvision


def _shift_hue(image: np.ndarray, shift: float) -> np.ndarray:
    """Rotate the hue by ``shift`` (|shift| <= 0.5 of the colour circle) through OpenCV's float HSV."""
    hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV)  # float32: H in [0, 360)
    hue = hsv[..., 0]
    hue += 360.0 * shift  # in (-180, 540): one wrap at most (np.mod would cost 6x the two conversions)
    hue[hue < 0.0] += 360.0
    hue[hue >= 360.0] -= 360.0
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)


def gaussian_noise(shape: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
    """float32 standard normal samples of ``shape``, seeded from ``rng``.

    torch's vectorised sampler on a generator seeded from one ``rng`` draw: ~2.5x faster than
    ``rng.standard_normal`` (measured at 320 x 240 x 3) and just as reproducible.
    """
    generator = torch.Generator().manual_seed(int(rng.integers(0, 2**63 - 1)))
    return torch.randn(shape, generator=generator, dtype=torch.float32).numpy()


def colour_jitter_matrix(image: np.ndarray, brightness: float, contrast: float, saturation: float) -> np.ndarray:
    """(3, 4) affine colour map of torchvision's brightness, then contrast, then saturation (no clipping between).

    Brightness scales by ``b``; contrast blends with the mean luma ``m`` of the brightened image;
    saturation blends each pixel with its luma. Luma weights sum to 1, so the saturation matrix
    keeps grey, and the composition is ``c b S x + (1 - c) m``.
    """
    mean = brightness * float(np.asarray(cv2.mean(image)[:3], np.float32) @ LUMA)
    sat = saturation * np.eye(3, dtype=np.float32) + (1 - saturation) * np.outer(np.ones(3, np.float32), LUMA)
    return np.hstack([contrast * brightness * sat, np.full((3, 1), (1 - contrast) * mean, np.float32)]).astype(np.float32)


class PhotometricAugment:
    """Callable ``(image, rng, pixel_scale) -> image``: the jitter in a fixed order, then blur and noise."""

    def __init__(self, config: AugmentConfig | None = None) -> None:
        self.config = config or AugmentConfig()

    def __call__(self, image: np.ndarray, rng: np.random.Generator, pixel_scale: float = 1.0) -> np.ndarray:
        if image.dtype != np.float32 or image.ndim != 3 or image.shape[2] != 3:
            raise ValueError(f"expected a float32 (H, W, 3) RGB image in [0, 1], got {image.dtype} {image.shape}")
        if not 0.0 < pixel_scale <= 1.0:
            raise ValueError(f"pixel_scale must be in (0, 1] (network pixels per camera pixel), got {pixel_scale}")
        c = self.config
        factors = [float(rng.uniform(1 - f, 1 + f)) for f in (c.brightness, c.contrast, c.saturation)]
        out = cv2.transform(image, colour_jitter_matrix(image, *factors))
        out = np.clip(out, 0.0, 1.0, out=out)
        out = _shift_hue(out, float(rng.uniform(-c.hue, c.hue)))
        if rng.random() < c.blur_prob:
            out = cv2.GaussianBlur(out, (0, 0), sigmaX=float(rng.uniform(*c.blur_sigma)) * pixel_scale)
        if rng.random() < c.noise_prob:
            std = float(rng.uniform(*c.noise_std)) * pixel_scale
            noise = gaussian_noise(out.shape, rng)
            noise *= std
            out += noise
        return np.clip(out, 0.0, 1.0, out=out)
