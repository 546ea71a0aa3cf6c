"""Over-fit: the ``small`` YOLOPose memorises two synthetic images (model, targets and criterion together).

Two random-textured images show 2 and 1 objects (filled projected boxes of distinct colours)
with known poses; their targets come from :func:`yolopose.data.targets.build_target`. Training the
``small`` preset on them alone must drive the total loss down at least 10x and put the
matched queries' keypoints within 2 px. Changes to the preset for the test: input 64 x 80
(CPU time) and dropout 0 (a memorisation test needs deterministic forward passes). The
learning rate is DETR's 1e-4: at 1e-3 the Hungarian assignment keeps swapping queries
between the two objects of one image for hundreds of steps. The final check runs the
network as it was optimised: BatchNorm (trained from scratch in ``small``) on batch
statistics, i.e. in training mode, without gradients. One intra-op thread: the trajectory
is then the same on every machine, and a loaded machine does not slow OpenMP to a crawl.
"""

import dataclasses
import time

import cv2
import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from yolopose.config import get_config
from yolopose.data.targets import build_target
from yolopose.geometry.keypoints import ibb_keypoints_3d, project
from yolopose.losses.criterion import SetCriterion, stack_model_points
from yolopose.models.model import YOLOPose

H, W = 64, 80
K = np.array([[1.125 * W, 0, W / 2], [0, 1.125 * W, H / 2], [0, 0, 1]])
SCENES = (((2, 13), ((-0.15, -0.02, 0.7), (0.17, 0.03, 0.8))), ((6,), ((0.02, 0.01, 0.6),)))
STEPS = 350
LR = 1e-4
MEAN, STD = np.array([0.485, 0.456, 0.406]), np.array([0.229, 0.224, 0.225])


def make_data(n_points: int):
    """Normalised (2, 3, H, W) images, their targets, (21, P, 3) model points and symmetric flags."""
    rng = np.random.default_rng(0)
    extents = {i: rng.uniform(0.05, 0.15, 3) for i in range(1, 22)}
    points = {i: rng.uniform(-0.5, 0.5, (n_points, 3)) * extents[i] for i in extents}
    images, targets = [], []
    for ids, ts in SCENES:
        img = cv2.resize(rng.uniform(0, 255, (8, 10, 3)), (W, H), interpolation=cv2.INTER_CUBIC)
        Rs = np.stack([Rotation.random(random_state=int(rng.integers(1000))).as_matrix() for _ in ids])
        for o, R, t in zip(ids, Rs, ts):
            corners = project(ibb_keypoints_3d(extents[o])[:8], R, np.array(t), K).astype(np.float32)
            cv2.fillConvexPoly(img, cv2.convexHull(corners).astype(np.int32), tuple(rng.uniform(0, 255, 3).tolist()))
        images.append((np.clip(img, 0, 255) / 255.0 - MEAN) / STD)
        targets.append(build_target(ids, Rs, np.array(ts), K, (H, W), extents, model_points=points))
    x = torch.as_tensor(np.stack(images), dtype=torch.float32).permute(0, 3, 1, 2)  # (2, 3, H, W)
    symmetric = torch.zeros(21, dtype=torch.bool)
    symmetric[[12, 15, 18, 19, 20]] = True  # obj_ids 13, 16, 19, 20, 21
    return x, targets, stack_model_points(points), symmetric


@pytest.fixture
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.mark.slow
def test_small_model_memorises_two_images(one_thread):
    torch.manual_seed(0)
    cfg = get_config("small")
    cfg = dataclasses.replace(cfg, image_size=(H, W), dropout=0.0, rotest_dropout=0.0)
    x, targets, model_points, symmetric = make_data(cfg.loss.n_model_points)
    model = YOLOPose(cfg)
    criterion = SetCriterion.from_config(cfg, model_points, symmetric)
    opt = torch.optim.AdamW(model.parameters(), lr=LR, weight_decay=1e-4, fused=True)
    start, history = time.time(), []
    for _ in range(STEPS):
        loss = criterion(model(x), targets)["loss"]
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 0.1)  # the paper's clipping
        opt.step()
        history.append(loss.item())
    elapsed = time.time() - start
    with torch.no_grad():
        out = model(x)
    errors = []
    for b, (src, tgt) in enumerate(criterion.matcher(out, targets)):
        diff = (out["pred_keypoints"][b, src] - targets[b]["keypoints"][tgt]) * torch.tensor([W, H])
        errors.append(diff.norm(dim=-1).max().item())  # worst keypoint of the image, pixels
    print(f"{STEPS} steps in {elapsed:.0f} s; loss {history[0]:.1f} -> {history[-1]:.2f}; max keypoint error {errors} px")
    assert history[-1] < history[0] / 10
    assert max(errors) < 2.0
