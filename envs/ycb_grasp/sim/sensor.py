"""Camera-sensor corruptions: what a deployed camera's image has and the renderer's does not.

:class:`ImageCorruption` declares the ranges; :class:`CorruptedCamera` draws one episode's
settings from them at :meth:`~CorruptedCamera.reset` (seeded) and applies them, in the order
a camera pipeline would, to every image it is given:

1. *motion blur*: a line kernel of ``blur_px`` pixels (drawn length) at a uniform angle;
2. *white balance*: per-channel gains drawn from ``white_balance`` (R and B independently, G = 1);
3. *sensor noise*: Gaussian read noise of ``noise_sigma`` grey levels (of 255), fresh per image;
4. *JPEG artefacts*: a JPEG round trip at ``jpeg_quality`` (OpenCV's encoder).

Images are (H, W, 3) uint8 RGB, row 0 at the top. A range ``(lo, hi)`` is drawn uniformly per
episode; ``None`` turns that corruption off.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

Range = tuple[float, float]


@dataclass(frozen=True)
class ImageCorruption:
    """Ranges of the per-episode corruption settings (see the module docstring); None = off.

    Attributes:
        blur_px: motion-blur kernel length, pixels (1 = none).
        white_balance: gain of the R and B channels relative to G.
        noise_sigma: standard deviation of the additive Gaussian noise, grey levels of 255.
        jpeg_quality: JPEG quality, 1..100.
    """

    blur_px: Range | None = (3.0, 9.0)
    white_balance: Range | None = (0.8, 1.2)
    noise_sigma: Range | None = (3.0, 8.0)
    jpeg_quality: Range | None = (25.0, 60.0)

    def __post_init__(self) -> None:
        limits = {"blur_px": (1, 64), "white_balance": (0.1, 10.0), "noise_sigma": (0.0, 128.0),
                  "jpeg_quality": (1, 100)}
        for name, (lo_ok, hi_ok) in limits.items():
            r = getattr(self, name)
            if r is not None and not (len(r) == 2 and lo_ok <= r[0] <= r[1] <= hi_ok):
                raise ValueError(f"ImageCorruption.{name} must be None or (lo, hi) with {lo_ok} <= lo <= hi <= {hi_ok}; "
                                 f"got {r!r}")


@dataclass(frozen=True)
class CorruptionSettings:
    """One episode's draw: kernel length (px) and angle (rad), R/G/B gains, noise sigma, JPEG quality."""

    blur_px: int
    blur_angle: float
    gains: tuple[float, float, float]
    noise_sigma: float
    jpeg_quality: int


class CorruptedCamera:
    """Applies an :class:`ImageCorruption` to camera images, seeded per episode."""

    def __init__(self, corruption: ImageCorruption) -> None:
        self.corruption = corruption
        self.settings: CorruptionSettings | None = None
        self._rng = np.random.default_rng(0)

    def reset(self, rng: np.random.Generator) -> CorruptionSettings:
        """Draw the episode's settings and seed the per-image noise from ``rng`` (7 draws, whatever is off)."""
        c = self.corruption
        u = rng.uniform(size=6)

        def pick(r: Range | None, x: float, off: float) -> float:
            return off if r is None else r[0] + x * (r[1] - r[0])

        self.settings = CorruptionSettings(
            blur_px=int(round(pick(c.blur_px, u[0], 1.0))), blur_angle=float(u[1] * np.pi),
            gains=(float(pick(c.white_balance, u[2], 1.0)), 1.0, float(pick(c.white_balance, u[3], 1.0))),
            noise_sigma=float(pick(c.noise_sigma, u[4], 0.0)), jpeg_quality=int(round(pick(c.jpeg_quality, u[5], 100.0))))
        self._rng = np.random.default_rng(int(rng.integers(2**63)))
        return self.settings

    def __call__(self, rgb: np.ndarray) -> np.ndarray:
        """The corrupted copy of ``rgb`` (H, W, 3) uint8."""
        if self.settings is None:
            raise RuntimeError("CorruptedCamera.reset(rng) must draw the episode's settings before images are corrupted")
        s, c = self.settings, self.corruption
        img = rgb.astype(np.float32)
        if s.blur_px > 1:
            img = cv2.filter2D(img, -1, motion_kernel(s.blur_px, s.blur_angle), borderType=cv2.BORDER_REFLECT)
        img *= np.array(s.gains, np.float32)
        if s.noise_sigma > 0:
            img += self._rng.normal(0.0, s.noise_sigma, img.shape).astype(np.float32)
        out = np.clip(np.rint(img), 0, 255).astype(np.uint8)
        if c.jpeg_quality is not None:
            ok, buf = cv2.imencode(".jpg", out[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, s.jpeg_quality])
            if not ok:
                raise RuntimeError("OpenCV failed to JPEG-encode the camera image")
            out = cv2.imdecode(buf, cv2.IMREAD_COLOR)[:, :, ::-1].copy()
        return out


def motion_kernel(length: int, angle: float) -> np.ndarray:
    """(L, L) float32 line kernel of ``length`` pixels at ``angle`` rad (0 = horizontal), sum 1."""
    k = np.zeros((length, length), np.float32)
    c = (length - 1) / 2
    d = np.array([np.cos(angle), np.sin(angle)]) * c
    cv2.line(k, (int(round(c - d[0])), int(round(c - d[1]))), (int(round(c + d[0])), int(round(c + d[1]))), 1.0, 1,
             cv2.LINE_AA)
    return k / k.sum()
