"""The batched criterion gives the per-layer implementation's values and gradients (tests/criterion_reference.py)."""

from __future__ import annotations

import json

import pytest
import torch

from criterion_reference import REFERENCE, criterion_terms, reference_case
from yolopose.losses.criterion import SetCriterion, nearest_l1

EXPECTED = json.loads(REFERENCE.read_text())


@pytest.mark.parametrize("class_loss", ["softmax", "focal"])
def test_terms_and_gradients_equal_the_previous_implementation(class_loss):
    got, expected = criterion_terms(class_loss), EXPECTED[class_loss]
    assert sorted(got) == sorted(expected)  # the same terms: final, _0, _1, loss and the gradient sums
    for k, v in expected.items():
        assert got[k] == pytest.approx(v, rel=2e-5, abs=1e-9), k


def test_without_aux_loss_only_the_final_layer_is_scored():
    config, points, symmetric, targets, outputs = reference_case("focal")
    config.aux_loss = False
    losses = SetCriterion(points, symmetric, config, num_classes=21, image_hw=(96, 128))(outputs, targets)
    assert not any(k.endswith(("_0", "_1")) for k in losses)
    expected = EXPECTED["focal"]
    assert float(losses["loss_rotation"]) == pytest.approx(expected["loss_rotation"], rel=2e-5)


def test_merged_nearest_search_equals_one_search_per_set():
    g = torch.Generator().manual_seed(3)
    points = (torch.rand(5, 400, 3, generator=g) - 0.5) * 0.3
    query = points @ torch.linalg.qr(torch.randn(5, 3, 3, generator=g))[0]
    dense = torch.stack([torch.cdist(q.double(), p.double(), p=1).argmin(-1) for q, p in zip(query, points)])
    assert torch.equal(nearest_l1(query, points), dense)
    assert nearest_l1(query[:0], points[:0]).shape == (0, 400)


def test_sloss_from_fewer_points_is_unbiased():
    """Averaged over draws, the SLoss of 60 of 300 query points equals the full SLoss."""
    from yolopose.losses.criterion import rotation_loss

    g = torch.Generator().manual_seed(5)
    points = (torch.rand(2, 300, 3, generator=g) - 0.5) * 0.1
    R = torch.linalg.qr(torch.randn(4, 3, 3, generator=g))[0]
    R = R * torch.linalg.det(R)[:, None, None].sign()  # proper rotations
    symmetric = torch.tensor([True, True])
    full = rotation_loss(R[:2], R[2:], points, symmetric)
    assert torch.equal(rotation_loss(R[:2], R[2:], points, symmetric, sloss_points=300), full)
    torch.manual_seed(0)
    draws = torch.stack([rotation_loss(R[:2], R[2:], points, symmetric, sloss_points=60) for _ in range(400)])
    assert not torch.equal(draws[0], draws[1])
    torch.testing.assert_close(draws.mean(0), full, rtol=0.02, atol=0)


def test_sloss_points_out_of_range_are_refused():
    from yolopose import get_config

    config = get_config("small")
    assert config.loss.sloss_points == 300
    config.loss.sloss_points = 2000
    with pytest.raises(ValueError, match="sloss_points"):
        config.validate()
