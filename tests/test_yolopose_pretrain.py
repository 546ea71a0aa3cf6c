"""yolopose pretrain-backbone: object crops, learning, and weights that ``train --backbone-weights`` loads."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from yolopose_data import OBJ_IDS, tiny_dataset
from yolopose.cli import main
from yolopose.data.bop import BopDataset
from yolopose.engine.backbone_pretrain import CropClassifier, ObjectCrops, PretrainOptions, evaluate_crops, pretrain
from yolopose.models.backbone import ResNet, load_backbone_weights
from yolopose.imaging import IMAGENET_MEAN, IMAGENET_STD


@pytest.fixture(scope="module")
def tiny(tmp_path_factory, ycb_root) -> Path:
    return tiny_dataset(tmp_path_factory)


def test_crops_are_seeded_labelled_and_centred_on_the_object(tiny):
    samples = list(BopDataset(tiny, "train"))
    crops = ObjectCrops(samples, crop=32)
    assert len(crops) == sum(len(s.objects) for s in samples)
    x, label = crops[(0, 7)]
    assert x.shape == (3, 32, 32) and x.dtype == torch.float32
    assert label == samples[0].objects[0].obj_id - 1 and label + 1 in OBJ_IDS
    torch.testing.assert_close(crops[(0, 7)][0], x)
    assert not torch.equal(crops[(0, 8)][0], x)
    # the crop holds the object: its centre pixel matches the image near the visible box centre
    image = samples[0].load_image().astype(np.float32) / 255.0
    bx, by, bw, bh = samples[0].objects[0].bbox_visib
    centre = image[int(by + bh / 2) - 3:int(by + bh / 2) + 4, int(bx + bw / 2) - 3:int(bx + bw / 2) + 4]
    pixel = x[:, 16, 16].numpy() * IMAGENET_STD + IMAGENET_MEAN
    assert np.abs(centre.reshape(-1, 3) - pixel).sum(1).min() < 0.25  # within the window (shift <= 15 %)
    with pytest.raises(ValueError, match="outside 1..2"):
        ObjectCrops(samples, crop=32, num_classes=2)


def test_pretraining_learns_and_writes_torchvision_weights(tiny, tmp_path):
    out = tmp_path / "bb.safetensors"
    options = PretrainOptions(data=[tiny / "train"], out=out, iters=40, batch=16, crop=32, lr=2e-3,
                              val=[tiny / "test"], workers=0, progress=False)
    torch.manual_seed(0)
    samples = list(BopDataset(tiny, "train"))
    untrained = evaluate_crops(CropClassifier("resnet18", "batch", 21), samples, 32, 21)
    report = pretrain(options)
    assert report.iterations == 40 and report.crops_seen == 640
    assert report.train_accuracy > max(0.6, untrained + 0.2), (report.train_accuracy, untrained)
    assert 0.0 <= report.val_accuracy <= 1.0
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["report"]["iterations"] == 40 and meta["options"]["crop"] == 32
    backbone = ResNet("resnet18", "batch")
    load_backbone_weights(backbone, out)  # fc is skipped; every trunk name must match torchvision's
    from safetensors.torch import load_file
    state = load_file(str(out))
    assert state["fc.weight"].shape == (21, 512)
    for k, v in backbone.state_dict().items():
        torch.testing.assert_close(v, state[k], msg=k)


def test_cli_errors(tiny, tmp_path, capsys):
    assert main(["pretrain-backbone", "--data", str(tiny / "train"), "--out", str(tmp_path / "w.pth"),
                 "--iters", "1", "--no-progress"]) == 2
    assert "must name a .safetensors file" in capsys.readouterr().err
