"""Translation encoding (PoseCNN representation) shared by the heads, targets and inference.

A translation ``t = (tx, ty, tz)`` in the camera frame (metres) is encoded as the projected
object centre in normalised image coordinates plus the depth the object would have in the
YCB-Video camera's image::

    (u / W, v / H, tz / r),   with (u, v, 1)^T ~ K t   (u, v in pixels of the W x H image),
    r = sqrt(fx fy / (W H)) / REFERENCE_FOCAL           (:func:`focal_ratio`)

Normalised coordinates do not change when the image is resized, so a network input of a
different size than the camera image only needs ``K`` and ``(H, W)`` to decode. The depth code is
what the image shows: an object's size in the image is ``f X / z`` (focal length in units of
the image size), so a network reads ``tz / r`` from it whatever the camera. For the YCB-V camera
at any image size ``r = 1`` and the code is the depth itself; a wide-angle camera (the env's wrist
camera, ``r = 0.4``) gets its depths scaled back at decoding instead of read as the YCB-V
camera's.
"""

from __future__ import annotations

import math

import torch
from ycbv import CAMERA_INTRINSICS, CAMERA_WH

#: sqrt(fx fy / (W H)) of the YCB-V camera: its focal length in units of the image size.
REFERENCE_FOCAL = math.sqrt(CAMERA_INTRINSICS[0] * CAMERA_INTRINSICS[1] / (CAMERA_WH[0] * CAMERA_WH[1]))


def focal_ratio(K: torch.Tensor, image_hw: tuple[int, int]) -> torch.Tensor:
    """(3, 3) or (..., 3, 3) K of an (H, W) image -> (...) its focal length over the YCB-V camera's,
    both in units of the image size (1 for the YCB-V camera at any size)."""
    H, W = image_hw
    return torch.sqrt(K[..., 0, 0] * K[..., 1, 1] / (W * H)) / REFERENCE_FOCAL


def encode_translation(t: torch.Tensor, K: torch.Tensor, image_hw: tuple[int, int]) -> torch.Tensor:
    """(..., 3) translations (m, camera frame) -> (..., 3) (u/W, v/H, z[m] / r); K is (3, 3) or (..., 3, 3)."""
    H, W = image_hw
    uvw = (K @ t.unsqueeze(-1)).squeeze(-1)
    z = t[..., 2]
    return torch.stack([uvw[..., 0] / z / W, uvw[..., 1] / z / H, z / focal_ratio(K, image_hw)], dim=-1)


def decode_translation(code: torch.Tensor, K: torch.Tensor, image_hw: tuple[int, int]) -> torch.Tensor:
    """Inverse of :func:`encode_translation`: (..., 3) codes -> (..., 3) translations in metres."""
    H, W = image_hw
    z = code[..., 2] * focal_ratio(K, image_hw)
    pix = torch.stack([code[..., 0] * W * z, code[..., 1] * H * z, z], dim=-1)
    return (torch.linalg.inv(K) @ pix.unsqueeze(-1)).squeeze(-1)
