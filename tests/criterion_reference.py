"""Fixed, seeded criterion inputs for tests/test_criterion_reference.py (importable, no test inside).

``reference_case(class_loss)`` builds the model points, targets and three-layer outputs (final + 2
aux) of a batch of four images with 0-4 objects each, some of them symmetric; the loss terms of
the per-layer criterion that preceded the batched one (commit 2de80ae) on these inputs are stored
in ``tests/data/criterion_reference.json`` (``python tests/criterion_reference.py`` wrote them
from that commit).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from yolopose.config import LossConfig

REFERENCE = Path(__file__).parent / "data" / "criterion_reference.json"
C, N, P, B, LAYERS = 21, 8, 300, 4, 3
HW = (96, 128)
SYMMETRIC_IDS = (1, 13, 16, 19, 20, 21)


def reference_case(class_loss: str) -> tuple[LossConfig, torch.Tensor, torch.Tensor, list[dict], dict]:
    """(loss config, (C, P, 3) model points, (C,) symmetric, targets, outputs with aux_outputs)."""
    g = torch.Generator().manual_seed(7)
    config = LossConfig(class_loss=class_loss, n_model_points=P, cross_ratio=1.0)
    points = (torch.rand(C, P, 3, generator=g) - 0.5) * (0.04 + 0.1 * torch.rand(C, 1, 3, generator=g))
    symmetric = torch.zeros(C, dtype=torch.bool)
    symmetric[[i - 1 for i in SYMMETRIC_IDS]] = True
    targets = []
    for n in (3, 0, 4, 2):
        labels = torch.randint(0, C, (n,), generator=g)
        labels[: min(n, 2)] = torch.tensor([0, 12])[: min(n, 2)]  # symmetric classes in every non-empty image
        rot = torch.as_tensor(Rotation.random(n, random_state=int(torch.randint(1 << 30, (1,), generator=g))).as_matrix()
                              if n else np.zeros((0, 3, 3)), dtype=torch.float32).reshape(n, 3, 3)
        targets.append({"labels": labels, "boxes": _boxes(g, n), "keypoints": torch.rand(n, 32, 2, generator=g),
                        "translation": torch.rand(n, 3, generator=g), "rotation": rot})
    num_logits = C + (class_loss == "softmax")
    layers = []
    for _ in range(LAYERS):
        rot = torch.as_tensor(Rotation.random(B * N, random_state=int(torch.randint(1 << 30, (1,), generator=g))).as_matrix(),
                              dtype=torch.float32).view(B, N, 3, 3)
        layers.append({"pred_logits": torch.randn(B, N, num_logits, generator=g),
                       "pred_boxes": _boxes(g, B * N).view(B, N, 4),
                       "pred_keypoints": torch.rand(B, N, 32, 2, generator=g),
                       "pred_translation": torch.rand(B, N, 3, generator=g), "pred_rotation": rot})
    outputs = dict(layers[-1], aux_outputs=layers[:-1])
    return config, points, symmetric, targets, outputs


def _boxes(g: torch.Generator, n: int) -> torch.Tensor:
    return torch.cat([0.3 + 0.4 * torch.rand(n, 2, generator=g), 0.05 + 0.3 * torch.rand(n, 2, generator=g)], 1)


def criterion_terms(class_loss: str) -> dict[str, float]:
    """Every loss term (and ``loss``) of this tree's SetCriterion on :func:`reference_case`, and
    ``grad:<layer>:<key>``: the sum of |d loss / d output| of each output of each layer."""
    from yolopose.losses.criterion import SetCriterion

    config, points, symmetric, targets, outputs = reference_case(class_loss)
    layers = {"final": outputs, **{f"aux{i}": a for i, a in enumerate(outputs["aux_outputs"])}}
    for layer in layers.values():
        for k, v in layer.items():
            if k != "aux_outputs":
                v.requires_grad_(True)
    criterion = SetCriterion(points, symmetric, config, num_classes=C, image_hw=HW)
    losses = criterion(outputs, targets, pose_scale=0.5)
    losses["loss"].backward()
    terms = {k: float(v.detach()) for k, v in losses.items()}
    terms.update({f"grad:{name}:{k}": float(v.grad.abs().sum()) for name, layer in layers.items()
                  for k, v in layer.items() if k != "aux_outputs"})
    return terms


if __name__ == "__main__":
    REFERENCE.parent.mkdir(exist_ok=True)
    REFERENCE.write_text(json.dumps({c: criterion_terms(c) for c in ("softmax", "focal")}, indent=1, sort_keys=True) + "\n")
    print(REFERENCE.read_text()[:800])
