"""RotEst: object rotation from the predicted 2D keypoints, and the 6D rotation representation.

RotEst is an MLP of ``rotest_layers`` linear layers (paper: 6, hidden 1024, ReLU, dropout 0.5
after every hidden layer) from the 2K = 64 normalised keypoint coordinates ``(x/W, y/H)`` of one
object to the continuous 6D representation of Zhou et al. (CVPR 2019), turned into a rotation
matrix by Gram-Schmidt. The keypoints are NOT detached: the pose loss also trains the keypoint
head and everything below it (the paper trains end to end; the pose loss weight is 0.02).

Under bfloat16 autocast only the hidden layers run in bf16 (see :meth:`RotEst.forward`).

6D convention: the two 3-vectors are the first two COLUMNS of R (camera-from-model rotation).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from yolopose.models.dropout import Dropout


def rotation_6d_to_matrix(d6: torch.Tensor) -> torch.Tensor:
    """(..., 6) -> (..., 3, 3) rotation matrices (orthonormal, det +1) by Gram-Schmidt.

    Columns: b1 = a1/|a1|, b2 = the part of a2 orthogonal to b1, normalised, b3 = b1 x b2.
    """
    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = F.normalize(a1, dim=-1)
    b2 = F.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1)
    b3 = torch.stack(  # b1 x b2, written out (ONNX has no cross product)
        [
            b1[..., 1] * b2[..., 2] - b1[..., 2] * b2[..., 1],
            b1[..., 2] * b2[..., 0] - b1[..., 0] * b2[..., 2],
            b1[..., 0] * b2[..., 1] - b1[..., 1] * b2[..., 0],
        ],
        dim=-1,
    )
    return torch.stack([b1, b2, b3], dim=-1)


def matrix_to_rotation_6d(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation matrices -> (..., 6): first column then second column."""
    return torch.cat([R[..., :, 0], R[..., :, 1]], dim=-1)


class RotEst(nn.Module):
    """(..., K, 2) normalised keypoints -> (..., 3, 3) rotation matrices."""

    def __init__(self, num_keypoints: int = 32, hidden: int = 1024, num_layers: int = 6, dropout: float = 0.5):
        super().__init__()
        if num_layers < 2:
            raise ValueError(f"RotEst needs at least 2 layers, got {num_layers}")
        dims = [2 * num_keypoints] + [hidden] * (num_layers - 1)
        blocks: list[nn.Module] = []
        for a, b in zip(dims[:-1], dims[1:]):
            blocks += [nn.Linear(a, b), nn.ReLU(inplace=True), Dropout(dropout)]
        blocks.append(nn.Linear(hidden, 6))
        self.mlp = nn.Sequential(*blocks)

    def forward(self, keypoints: torch.Tensor) -> torch.Tensor:
        """(..., K, 2) -> (..., 3, 3). The first and last layers and Gram-Schmidt run in float32; the
        hidden layers follow the caller's autocast (bfloat16 there: 3x faster on CPU, inputs and
        outputs keep full precision)."""
        layers = list(self.mlp)
        with torch.autocast(keypoints.device.type, enabled=False):
            x = layers[0](keypoints.flatten(-2).float())  # (..., 2K) -> (..., hidden)
        for layer in layers[1:-1]:
            x = layer(x)
        with torch.autocast(keypoints.device.type, enabled=False):
            return rotation_6d_to_matrix(layers[-1](x.float()))  # (..., 6) -> (..., 3, 3)
