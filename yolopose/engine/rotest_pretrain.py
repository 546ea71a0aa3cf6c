"""RotEst trained on its own, from the annotations' keypoints (``yolopose pretrain-rotest``).

RotEst maps an object's 32 normalised IBB keypoints to its rotation. The keypoints it is meant to
read are the projections of the object's interpolated bounding box, which every annotation
gives exactly (:func:`yolopose.data.targets.build_target`), so the MLP can learn that map before
the network predicts a single keypoint: from the annotated objects of the training splits (no
image is read), their keypoints perturbed as a keypoint head errs, scored by the criterion's
PLoss / SLoss (:func:`yolopose.losses.criterion.rotation_loss`) on the model points.

Perturbation of each drawn object (units of the image size, the keypoints' own): its keypoints
scaled about their centre by ``1 + N(0, scale_jitter)``, then per-coordinate Gaussian noise of
a standard deviation drawn per object from ``U(0, max_noise)``. The loss reads ``model_points`` of
each model's points (every k-th of the criterion's).

Written: ``out`` (a safetensors file of RotEst's state dict, ``mlp.*``) and ``out`` with suffix
``.json`` (the settings, the seconds, and the curve: the median rotation error in degrees of the
``dev`` annotations' objects without a symmetry, from their keypoints under the same perturbation,
a fixed draw). ``yolopose train
--rotest-weights out`` starts a run's RotEst from the file; the recipe does it for its first
phase. Not the paper's training (it trains RotEst end to end only): an option past it.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file
from tqdm import tqdm

from yolopose.config import YOLOPoseConfig
from yolopose.data.dataset import PoseDataset, open_datasets
from yolopose.engine.options import RotEstPretrainOptions
from yolopose.losses.criterion import rotation_loss
from yolopose.models.rotest import RotEst
from yolopose.precision import autocast, resolve_precision


def annotated_keypoints(dataset: PoseDataset) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Every annotated object of ``dataset``: (M, 32, 2) normalised keypoints, (M, 3, 3) rotations, (M,) labels."""
    targets = [dataset.target(i)[0] for i in range(len(dataset))]
    if not any(len(t["labels"]) for t in targets):
        raise ValueError("the splits hold no annotated objects to train RotEst on")
    return tuple(torch.cat([t[k] for t in targets]) for k in ("keypoints", "rotation", "labels"))


def perturb(keypoints: torch.Tensor, generator: torch.Generator, max_noise: float, scale_jitter: float) -> torch.Tensor:
    """(M, K, 2) keypoints -> the same, scaled about each object's centre and noised (see the module docstring)."""
    M = keypoints.shape[0]
    centre = keypoints.mean(1, keepdim=True)
    scale = 1.0 + scale_jitter * torch.randn(M, 1, 1, generator=generator)
    sigma = max_noise * torch.rand(M, 1, 1, generator=generator)
    return centre + (keypoints - centre) * scale + sigma * torch.randn(keypoints.shape, generator=generator)


def geodesic_degrees(R_a: torch.Tensor, R_b: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotations -> (...) angle of R_a^T R_b in degrees."""
    cos = ((R_a.transpose(-1, -2) @ R_b).diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2
    return torch.rad2deg(torch.arccos(cos.clamp(-1.0, 1.0)))


def build_rotest(config: YOLOPoseConfig) -> RotEst:
    """The RotEst of a network of ``config``."""
    return RotEst(config.num_keypoints, config.rotest_hidden, config.rotest_layers, config.rotest_dropout)


def load_rotest_weights(rotest: RotEst, path: str | Path) -> None:
    """Load a :func:`pretrain_rotest` file into ``rotest``; a ValueError names a file of another RotEst size."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"RotEst weights {path} do not exist; write them with `yolopose pretrain-rotest --out {path}`")
    state = load_file(str(path))
    ours = rotest.state_dict()
    wrong = [f"{k}: {tuple(state[k].shape)} != {tuple(v.shape)}" for k, v in ours.items() if k in state and state[k].shape != v.shape]
    missing, extra = sorted(set(ours) - set(state)), sorted(set(state) - set(ours))
    if wrong or missing or extra:
        raise ValueError(f"{path} is not the RotEst of this config (rotest_hidden, rotest_layers, num_keypoints): "
                         f"{'; '.join(wrong + [f'missing {k}' for k in missing] + [f'unexpected {k}' for k in extra])}")
    rotest.load_state_dict(state)


def pretrain_rotest(options: RotEstPretrainOptions) -> Path:
    """Train RotEst on the annotations of ``options.data``; returns the written weights file."""
    options.validate()
    config, out = options.config, Path(options.out)
    precision = resolve_precision(options.precision, "cpu")
    train = open_datasets(options.data, config)
    keypoints, rotations, labels = annotated_keypoints(train)
    points = train.objects.stacked_points(config.num_classes)  # (C, P, 3) m
    points = points[:, :: max(1, points.shape[1] // options.model_points)][:, :options.model_points]
    symmetric = train.objects.symmetric_mask(config.num_classes)
    dev = None
    if options.dev is not None:
        dev_kp, dev_R, dev_labels = annotated_keypoints(open_datasets([options.dev], config))
        asymmetric = ~symmetric[dev_labels]  # a symmetric object's rotation has no single right answer
        if not asymmetric.any():
            raise ValueError(f"{options.dev} has no annotated object without a symmetry to score RotEst on")
        dev = (perturb(dev_kp[asymmetric], torch.Generator().manual_seed(1), options.max_noise, options.scale_jitter),
               dev_R[asymmetric])
    torch.manual_seed(options.seed)
    rotest = build_rotest(config)
    optimizer = torch.optim.AdamW(rotest.parameters(), lr=options.lr, weight_decay=options.weight_decay)
    generator = torch.Generator().manual_seed(options.seed)
    curve: list[dict] = []
    start = time.perf_counter()

    def score(step: int) -> None:
        if dev is None:
            return
        rotest.eval()
        with torch.no_grad():
            error = float(geodesic_degrees(rotest(dev[0]), dev[1]).median())
        rotest.train()
        curve.append({"step": step, "seconds": round(time.perf_counter() - start, 2), "dev_median_deg": round(error, 2)})

    score(0)
    for step in tqdm(range(1, options.steps + 1), desc="pretrain RotEst", disable=not options.progress):
        idx = torch.randint(len(keypoints), (options.batch,), generator=generator)
        with autocast(precision, torch.device("cpu")):
            R = rotest(perturb(keypoints[idx], generator, options.max_noise, options.scale_jitter))
        loss = rotation_loss(rotations[idx], R, points[labels[idx]], symmetric[labels[idx]]).mean()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        if step % options.eval_every == 0 or step == options.steps:
            score(step)
    out.parent.mkdir(parents=True, exist_ok=True)
    save_file({k: v.contiguous() for k, v in rotest.state_dict().items()}, str(out))
    settings = {k: v for k, v in asdict(options).items() if k not in ("config", "progress", "out")}
    settings["data"], settings["dev"] = [Path(d).name for d in options.data], options.dev and Path(options.dev).name
    record = {"settings": settings, "objects": len(keypoints), "seconds": round(time.perf_counter() - start, 2),
              "precision": precision, "curve": curve}
    out.with_suffix(".json").write_text(json.dumps(record, indent=1) + "\n")
    return out
