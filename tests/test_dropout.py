"""yolopose.models.dropout.Dropout: inverted dropout with numpy-drawn CPU masks, seeded from torch."""

from __future__ import annotations

import pytest
import torch

from yolopose.models.dropout import Dropout


def test_masks_follow_torchs_seed_and_keep_the_expected_share():
    layer = Dropout(0.1).train()
    x = torch.ones(200_000)
    torch.manual_seed(3)
    a = layer(x)
    torch.manual_seed(3)
    b = layer(x)
    assert torch.equal(a, b) and not torch.equal(a, layer(x))  # same seed, same mask; the stream moves on
    kept = a != 0
    assert kept.float().mean().item() == pytest.approx(0.9, abs=0.003)
    assert torch.allclose(a[kept], torch.tensor(65536 / (65536 - 6554)))  # 1 / the quantised keep probability
    assert a.mean().item() == pytest.approx(1.0, abs=0.01)  # inverted dropout keeps the expectation


def test_gradient_is_the_mask_and_eval_is_identity():
    layer = Dropout(0.5).train()
    x = torch.randn(64, 32, dtype=torch.bfloat16, requires_grad=True)
    y = layer(x)
    assert y.dtype == torch.bfloat16
    y.sum().backward()
    assert torch.equal(x.grad, (y != 0).to(x.dtype) * 2.0)
    layer.eval()
    assert layer(x) is x
    assert Dropout(0.0).train()(x) is x
    with pytest.raises(ValueError, match="dropout probability"):
        Dropout(1.0)
