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


# ---------------------------------------------------------------- yolopose pretrain-rotest


def test_rotest_pretraining_learns_rotations_from_the_annotations(tiny, tmp_path):
    from yolopose import get_config
    from yolopose.engine.options import RotEstPretrainOptions
    from yolopose.engine.rotest_pretrain import build_rotest, load_rotest_weights, pretrain_rotest

    config = get_config("small")
    out = tmp_path / "rotest.safetensors"
    options = RotEstPretrainOptions(data=[tiny / "train"], out=out, config=config, dev=tiny / "train", steps=300, batch=64,
                                    lr=1e-3, max_noise=0.0, scale_jitter=0.0, eval_every=150, precision="fp32",
                                    progress=False)
    assert pretrain_rotest(options) == out
    record = json.loads(out.with_suffix(".json").read_text())
    curve = [p["dev_median_deg"] for p in record["curve"]]
    assert [p["step"] for p in record["curve"]] == [0, 150, 300] and record["objects"] > 0
    assert curve[0] > 60 and curve[-1] < 0.5 * curve[0], curve  # fits the annotations' rotations
    rotest = build_rotest(config)
    load_rotest_weights(rotest, out)
    from safetensors.torch import load_file
    for k, v in load_file(str(out)).items():
        torch.testing.assert_close(rotest.state_dict()[k], v, msg=k)
    bigger = get_config("cpu")  # another rotest_hidden
    with pytest.raises(ValueError, match="is not the RotEst of this config"):
        load_rotest_weights(build_rotest(bigger), out)


def test_perturbation_is_seeded_and_keeps_each_objects_centre():
    from yolopose.engine.rotest_pretrain import perturb

    kp = torch.rand(50, 32, 2)
    a = perturb(kp, torch.Generator().manual_seed(3), 0.0, 0.1)
    torch.testing.assert_close(a.mean(1), kp.mean(1))  # a pure scale about the centre
    assert not torch.allclose(a, kp)
    torch.testing.assert_close(perturb(kp, torch.Generator().manual_seed(3), 0.04, 0.1),
                               perturb(kp, torch.Generator().manual_seed(3), 0.04, 0.1))
    noisy = perturb(kp, torch.Generator().manual_seed(3), 0.04, 0.0) - kp
    assert 0.01 < float(noisy.std()) < 0.04  # sigma ~ U(0, 0.04): RMS 0.023


def test_train_starts_rotest_from_the_file_and_the_cli_checks_it(tiny, tmp_path, capsys):

    weights = tmp_path / "rotest.safetensors"
    assert main(["pretrain-rotest", "--data", str(tiny / "train"), "--out", str(weights), "--steps", "2",
                 "--batch", "8", "--no-progress"]) == 0
    assert "wrote" in capsys.readouterr().out
    run = tmp_path / "run"
    assert main(["train", "--data", str(tiny / "train"), "--out", str(run), "--iters", "1", "--batch", "2",
                 "--workers", "0", "--no-progress", "--precision", "fp32", "--set", "image_size=[72,96]",
                 "--rotest-weights", str(weights), "--ckpt-every", "1", "--no-augment"]) == 0
    assert main(["train", "--data", str(tiny / "train"), "--out", str(run), "--iters", "2", "--batch", "2",
                 "--workers", "0", "--no-progress", "--resume", "--rotest-weights", str(weights)]) == 2
    assert "a resumed run keeps its own" in capsys.readouterr().err
    assert main(["train", "--data", str(tiny / "train"), "--out", str(tmp_path / "run2"), "--iters", "1",
                 "--workers", "0", "--no-progress", "--rotest-weights", str(tmp_path / "none.safetensors")]) == 2
    assert "pretrain-rotest --out" in capsys.readouterr().err
