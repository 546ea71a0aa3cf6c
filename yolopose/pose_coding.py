"""Translation encoding (PoseCNN representation) shared by the heads, targets and inference.

A translation ``t = (tx, ty, tz)`` in the camera frame (metres) is encoded as the projected
object centre in normalised image coordinates plus the depth::

    (u / W, v / H, tz),   with (u, v, 1)^T ~ K t   (u, v in pixels of the W x H image)

Normalised coordinates do not change when the image is resized, so a network input of a
different size than the camera image only needs ``K`` and ``(H, W)`` to decode.
"""

from __future__ import annotations

import torch


def encode_translation(t: torch.Tensor, K: torch.Tensor, image_hw: tuple[int, int]) -> torch.Tensor:
    """(..., 3) translations (m, camera frame) -> (..., 3) (u/W, v/H, z[m]); K is (3, 3) or (..., 3, 3)."""
    H, W = image_hw
    uvw = (K @ t.unsqueeze(-1)).squeeze(-1)
    z = t[..., 2]
    return torch.stack([uvw[..., 0] / z / W, uvw[..., 1] / z / H, z], dim=-1)


def decode_translation(code: torch.Tensor, K: torch.Tensor, image_hw: tuple[int, int]) -> torch.Tensor:
    """Inverse of :func:`encode_translation`: (..., 3) codes -> (..., 3) translations in metres."""
    H, W = image_hw
    z = code[..., 2]
    pix = torch.stack([code[..., 0] * W * z, code[..., 1] * H * z, z], dim=-1)
    return (torch.linalg.inv(K) @ pix.unsqueeze(-1)).squeeze(-1)
