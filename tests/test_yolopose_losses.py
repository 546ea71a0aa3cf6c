"""Box ops, Hungarian matcher, target construction and the YOLOPose criterion (CPU, seeded)."""

import dataclasses
import itertools

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from yolopose.config import LossConfig
from yolopose.data.targets import boxes_from_masks, build_target, projected_boxes
from yolopose.geometry.keypoints import CROSS_RATIO, EDGE_QUADS, ibb_keypoints_3d, project
from yolopose.losses.criterion import (SetCriterion, cross_ratio_loss, cross_ratio_sq, num_boxes_across_ranks,
                                      rotation_loss)
from yolopose.losses.matcher import HungarianMatcher
from yolopose.box_ops import box_cxcywh_to_xyxy, box_xyxy_to_cxcywh, generalized_box_iou
from yolopose.pose_coding import decode_translation

C, N, P = 21, 6, 64  # classes, queries, model points per class (small for speed)
HW = (120, 160)
K = np.array([[150.0, 0, 80], [0, 150.0, 60], [0, 0, 1]])


def random_pose(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    R = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
    t = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), rng.uniform(0.6, 1.0)])
    return R, t


def random_boxes(g: torch.Generator, n: int) -> torch.Tensor:
    """(n, 4) valid cxcywh boxes in [0, 1]."""
    return torch.cat([0.3 + 0.4 * torch.rand(n, 2, generator=g), 0.05 + 0.3 * torch.rand(n, 2, generator=g)], 1)


@pytest.fixture(scope="module")
def scene():
    """Model points, extents and the targets of two images with 2 and 3 objects."""
    rng = np.random.default_rng(0)
    extents = {i: rng.uniform(0.04, 0.12, 3) for i in range(1, C + 1)}
    points = {i: (rng.uniform(-0.5, 0.5, (P, 3)) * extents[i]) for i in extents}
    targets = []
    for ids in ([3, 13], [5, 16, 21]):
        poses = [random_pose(rng) for _ in ids]
        targets.append(build_target(ids, np.stack([p[0] for p in poses]), np.stack([p[1] for p in poses]), K, HW,
                                    extents, model_points=points))
    model_points = torch.as_tensor(np.stack([points[i] for i in range(1, C + 1)]), dtype=torch.float32)
    symmetric = torch.zeros(C, dtype=torch.bool)
    symmetric[[12, 15, 18, 19, 20]] = True  # obj_ids 13, 16, 19, 20, 21
    return targets, model_points, symmetric


def perfect_outputs(targets, seed: int = 0) -> dict:
    """Outputs whose matched queries equal the targets (confident logits), others random no-object."""
    g = torch.Generator().manual_seed(seed)
    B = len(targets)
    logits = torch.full((B, N, C + 1), -10.0)
    logits[..., C] = 10.0
    out = {"pred_logits": logits, "pred_boxes": random_boxes(g, B * N).view(B, N, 4),
           "pred_keypoints": torch.rand(B, N, 32, 2, generator=g),
           "pred_translation": torch.rand(B, N, 3, generator=g),
           "pred_rotation": torch.eye(3).expand(B, N, 3, 3).clone()}
    for b, t in enumerate(targets):
        n = len(t["labels"])
        slots = torch.arange(N - n, N)  # not the first slots, so the matcher must find them
        out["pred_logits"][b, slots, :] = -10.0
        out["pred_logits"][b, slots, t["labels"]] = 10.0
        out["pred_boxes"][b, slots] = t["boxes"]
        out["pred_keypoints"][b, slots] = t["keypoints"]
        out["pred_translation"][b, slots] = t["translation"]
        out["pred_rotation"][b, slots] = t["rotation"]
    return out


def noisy_outputs(targets, seed: int = 1) -> dict:
    out = perfect_outputs(targets)
    g = torch.Generator().manual_seed(seed)
    B = len(targets)
    out["pred_logits"] = torch.randn(B, N, C + 1, generator=g)
    out["pred_boxes"] = (out["pred_boxes"] + 0.02 * torch.randn(B, N, 4, generator=g)).clamp(0.01, 0.99)
    out["pred_keypoints"] = out["pred_keypoints"] + 0.02 * torch.randn(B, N, 32, 2, generator=g)
    out["pred_translation"] = out["pred_translation"] + 0.05 * torch.randn(B, N, 3, generator=g)
    rot = torch.as_tensor(Rotation.random(B * N, random_state=seed).as_matrix(), dtype=torch.float32)
    out["pred_rotation"] = rot.view(B, N, 3, 3)
    return out


def make_criterion(model_points, symmetric, **overrides) -> SetCriterion:
    cfg = dataclasses.replace(LossConfig(n_model_points=P), **overrides)
    return SetCriterion(model_points, symmetric, cfg, num_classes=C, image_hw=HW)


# ----------------------------------------------------------------------------- box ops


def test_box_conversions_round_trip_and_giou_values():
    g = torch.Generator().manual_seed(0)
    boxes = random_boxes(g, 7)
    assert torch.allclose(box_xyxy_to_cxcywh(box_cxcywh_to_xyxy(boxes)), boxes, atol=1e-6)
    a = torch.tensor([[0.0, 0.0, 2.0, 2.0]])
    b = torch.tensor([[1.0, 1.0, 3.0, 3.0], [0.0, 0.0, 2.0, 2.0], [3.0, 0.0, 4.0, 1.0]])
    giou = generalized_box_iou(a, b)[0]
    # overlap 1, union 7, hull 9: 1/7 - 2/9; identical: 1; disjoint: 0 - (8 - 5) / 8
    assert torch.allclose(giou, torch.tensor([1 / 7 - 2 / 9, 1.0, -3 / 8]), atol=1e-6)
    with pytest.raises(ValueError, match="x1 < x0"):
        generalized_box_iou(torch.tensor([[1.0, 1.0, 0.0, 0.0]]), a)


# ----------------------------------------------------------------------------- matcher


def brute_force_cost(cost: np.ndarray) -> float:
    n_pred, n_tgt = cost.shape
    return min(sum(cost[p, j] for j, p in enumerate(perm)) for perm in itertools.permutations(range(n_pred), n_tgt))


@pytest.mark.parametrize("seed", range(5))
def test_matcher_equals_brute_force(seed):
    g = torch.Generator().manual_seed(seed)
    B, n_pred = 2, 5
    outputs = {"pred_logits": torch.randn(B, n_pred, C + 1, generator=g),
               "pred_boxes": random_boxes(g, B * n_pred).view(B, n_pred, 4)}
    targets = [{"labels": torch.randint(0, C, (n,), generator=g), "boxes": random_boxes(g, n)} for n in (3, 4)]
    matcher = HungarianMatcher(LossConfig())
    indices = matcher(outputs, targets)
    cost = matcher.cost_matrix(outputs, targets)
    offset = 0
    for b, (src, tgt) in enumerate(indices):
        n = len(targets[b]["labels"])
        block = cost[b, :, offset:offset + n].numpy()
        offset += n
        assert src.dtype == tgt.dtype == torch.int64
        assert sorted(tgt.tolist()) == list(range(n)) and len(set(src.tolist())) == n
        assert block[src, tgt].sum() == pytest.approx(brute_force_cost(block), abs=1e-5)


def test_matcher_cost_terms_and_empty_targets():
    """One exact prediction per target is found; an image without objects gets empty indices."""
    targets = [{"labels": torch.tensor([4]), "boxes": torch.tensor([[0.5, 0.5, 0.2, 0.2]])},
               {"labels": torch.zeros(0, dtype=torch.int64), "boxes": torch.zeros(0, 4)}]
    logits = torch.zeros(2, 3, C + 1)
    logits[0, 2, 4] = 8.0
    boxes = torch.tensor([[0.2, 0.2, 0.1, 0.1], [0.5, 0.5, 0.3, 0.3], [0.5, 0.5, 0.2, 0.2]]).expand(2, 3, 4)
    (src, tgt), (src1, tgt1) = HungarianMatcher()({"pred_logits": logits, "pred_boxes": boxes}, targets)
    assert src.tolist() == [2] and tgt.tolist() == [0]
    assert len(src1) == len(tgt1) == 0
    with pytest.raises(ValueError, match="one dict per image"):
        HungarianMatcher()({"pred_logits": logits, "pred_boxes": boxes}, targets[:1])


# ----------------------------------------------------------------------------- targets


def test_build_target_encodings(scene):
    targets, _, _ = scene
    t = targets[0]
    assert t["labels"].tolist() == [2, 12]
    assert t["boxes"].shape == (2, 4) and t["keypoints"].shape == (2, 32, 2)
    assert t["rotation"].shape == (2, 3, 3) and t["translation"].shape == (2, 3)
    # the encoded translation decodes back to a point that projects onto the keypoint centroid
    tr = decode_translation(t["translation"].double(), torch.as_tensor(K), HW)
    centre = project(np.zeros((1, 3)), np.eye(3), tr[0].numpy(), K) / np.array([HW[1], HW[0]])
    corners = t["keypoints"][0, :8].double().numpy()  # the projected centre lies inside the corners
    assert np.allclose(centre[0], t["translation"][0, :2].numpy(), atol=1e-6)
    assert (corners.min(0) < centre[0]).all() and (centre[0] < corners.max(0)).all()


def test_the_depth_code_is_the_depth_the_ycbv_camera_would_see():
    """The YCB-V camera's codes are the depths themselves at any image size; a camera with 0.4x its
    focal length (the env's wrist camera) codes an object at 0.3 m as 0.75 m (where it looks that
    large to the YCB-V camera) and decodes it back to 0.3 m."""
    from ycbv import CAMERA_INTRINSICS, CAMERA_WH
    from yolopose.pose_coding import encode_translation, focal_ratio

    fx, fy, cx, cy = CAMERA_INTRINSICS
    t = torch.tensor([0.05, -0.02, 0.3], dtype=torch.float64)
    for scale in (1.0, 0.5, 0.25):
        W, H = round(CAMERA_WH[0] * scale), round(CAMERA_WH[1] * scale)
        K = torch.tensor([[fx * scale, 0, cx * scale], [0, fy * scale, cy * scale], [0, 0, 1]], dtype=torch.float64)
        assert float(focal_ratio(K, (H, W))) == pytest.approx(1.0, abs=1e-12)
        assert float(encode_translation(t, K, (H, W))[2]) == pytest.approx(0.3, abs=1e-12)
    wide = torch.tensor([[0.4 * fx, 0, cx], [0, 0.4 * fy, cy], [0, 0, 1]], dtype=torch.float64)
    code = encode_translation(t, wide, (480, 640))
    assert float(code[2]) == pytest.approx(0.75)
    torch.testing.assert_close(decode_translation(code, wide, (480, 640)), t)


def test_projected_boxes_are_clipped_to_the_image():
    pts = np.array([[-0.1, -0.05, 0.0], [0.1, 0.05, 0.0]])
    t = np.array([[0.5, 0.0, 1.0]])  # u from 80 + 150 * 0.4 = 140 to 80 + 150 * 0.6 = 170 > W = 160
    box = projected_boxes([pts], np.eye(3)[None], t, K, HW)[0]
    assert np.allclose(box, [140, 60 - 150 * 0.05, 160, 60 + 150 * 0.05])
    target = build_target([4], np.eye(3)[None], t, K, HW, {4: np.array([0.2, 0.1, 0.05])}, model_points={4: pts})
    assert torch.allclose(target["boxes"][0], torch.tensor([150 / 160, 0.5, 20 / 160, 15 / 120]))


def test_boxes_from_masks_and_errors():
    masks = np.zeros((1, 10, 12), dtype=bool)
    masks[0, 2:5, 3:9] = True
    assert boxes_from_masks(masks).tolist() == [[3, 2, 9, 5]]
    with pytest.raises(ValueError, match="empty"):
        boxes_from_masks(np.zeros((1, 4, 4), dtype=bool))
    R, t = np.eye(3)[None], np.array([[0, 0, 1.0]])
    with pytest.raises(ValueError, match="obj_ids must be in 1..21"):
        build_target([22], R, t, K, HW, {22: np.ones(3)}, boxes_xyxy=[[0, 0, 5, 5]])
    with pytest.raises(ValueError, match="in front of the camera"):
        build_target([1], R, -t, K, HW, {1: np.ones(3)}, boxes_xyxy=[[0, 0, 5, 5]])
    with pytest.raises(ValueError, match="model_points"):
        build_target([1], R, t, K, HW, {1: np.ones(3)})


# ----------------------------------------------------------------------------- cross-ratio


def test_projected_ibb_edges_have_cross_ratio_four_thirds():
    rng = np.random.default_rng(7)
    for _ in range(50):
        extents = rng.uniform(0.02, 0.3, 3)
        R, t = random_pose(rng)
        f = rng.uniform(200, 1200)
        Ki = np.array([[f * rng.uniform(0.8, 1.2), 0, rng.uniform(100, 500)], [0, f, rng.uniform(100, 400)], [0, 0, 1]])
        kp = project(ibb_keypoints_3d(extents), R, t, Ki)  # (32, 2) pixels
        a, b, c, d = (kp[EDGE_QUADS[:, i]] for i in range(4))
        cr = np.linalg.norm(c - a, axis=1) * np.linalg.norm(d - b, axis=1) / (
            np.linalg.norm(c - b, axis=1) * np.linalg.norm(d - a, axis=1))
        assert np.allclose(cr, CROSS_RATIO, atol=1e-6)
        norm = torch.as_tensor(kp / np.array([640.0, 480.0]))  # normalised coordinates of a 640 x 480 image
        assert torch.allclose(cross_ratio_sq(norm), torch.full((12,), CROSS_RATIO**2, dtype=torch.float64), atol=1e-6)
        assert cross_ratio_loss(norm[None], (480, 640)).item() < 1e-10
        perturbed = norm + torch.as_tensor(rng.normal(0, 0.01, norm.shape))
        assert cross_ratio_loss(perturbed[None], (480, 640)).item() > 1e-4


# ----------------------------------------------------------------------------- criterion


def test_rotation_loss_ploss_sloss():
    rng = np.random.default_rng(3)
    pts = torch.as_tensor(rng.uniform(-0.05, 0.05, (2, 700, 3)))  # 700 > chunk size: several SLoss chunks
    Rg = torch.as_tensor(Rotation.random(2, random_state=0).as_matrix())
    Rp = torch.as_tensor(Rotation.random(2, random_state=1).as_matrix())
    sym = torch.tensor([False, True])
    loss = rotation_loss(Rg, Rp, pts, sym)
    gt, pr = pts @ Rg.transpose(1, 2), pts @ Rp.transpose(1, 2)
    assert loss[0].item() == pytest.approx((gt[0] - pr[0]).abs().sum(-1).mean().item())
    brute = (gt[1][:, None] - pr[1][None]).abs().sum(-1).min(1).values.mean()
    assert loss[1].item() == pytest.approx(brute.item())
    # the SLoss gradient (through the selected nearest pairs) equals autograd through the full min
    Rp.requires_grad_(True)
    grad = torch.autograd.grad(rotation_loss(Rg, Rp, pts, sym)[1], Rp)[0]
    pr = pts[1] @ Rp[1].T
    full = (gt[1][:, None] - pr[None]).abs().sum(-1).min(1).values.mean()
    assert torch.allclose(grad, torch.autograd.grad(full, Rp)[0], atol=1e-12)
    assert rotation_loss(Rg, Rg, pts, sym).abs().max().item() < 1e-12


def test_criterion_zero_when_predictions_equal_targets(scene):
    targets, pts, sym = scene
    losses = make_criterion(pts, sym)(perfect_outputs(targets), targets)
    for key in ("loss_bbox", "loss_giou", "loss_keypoints", "loss_rotation", "loss_translation"):
        assert losses[key].item() < 1e-5, key
    assert losses["loss_cross_ratio"].item() < 1e-6
    assert losses["loss_ce"].item() < 1e-3


def test_criterion_terms_finite_weighted_and_aux(scene):
    targets, pts, sym = scene
    out = noisy_outputs(targets)
    out["aux_outputs"] = [{k: v.clone() for k, v in noisy_outputs(targets, seed=5 + i).items()} for i in range(2)]
    base = make_criterion(pts, sym)(out, targets)
    terms = [k for k in base if k != "loss"]
    assert all(torch.isfinite(base[k]) and base[k] > 0 for k in terms)
    assert len(terms) == 7 * 3 and "loss_rotation_1" in base
    assert base["loss"].item() == pytest.approx(sum(base[k].item() for k in terms), rel=1e-5)
    no_aux = make_criterion(pts, sym, aux_loss=False)(out, targets)
    assert set(no_aux) == {k for k in base if not k[-1].isdigit()}
    weights = {"ce": "loss_ce", "bbox_l1": "loss_bbox", "bbox_giou": "loss_giou", "keypoint_l1": "loss_keypoints",
               "cross_ratio": "loss_cross_ratio"}
    for field, key in weights.items():
        scaled = make_criterion(pts, sym, **{field: getattr(LossConfig(), field) * 3})(out, targets)
        assert scaled[key].item() == pytest.approx(3 * base[key].item(), rel=1e-5), field
        assert scaled["loss_translation"].item() == pytest.approx(base["loss_translation"].item(), rel=1e-6)
    scaled = make_criterion(pts, sym, pose=0.06)(out, targets)
    for key in ("loss_rotation", "loss_translation", "loss_rotation_0"):
        assert scaled[key].item() == pytest.approx(3 * base[key].item(), rel=1e-5)


def test_no_object_weight_is_applied(scene):
    targets, pts, sym = scene
    out = noisy_outputs(targets)
    crit = make_criterion(pts, sym)
    indices = crit.matcher(out, targets)
    labels = torch.full((2, N), C)
    for b, (src, tgt) in enumerate(indices):
        labels[b, src] = targets[b]["labels"][tgt]
    nll = -out["pred_logits"].log_softmax(-1).gather(-1, labels[..., None])[..., 0]
    w = torch.where(labels == C, 0.4, 1.0)
    assert crit(out, targets)["loss_ce"].item() == pytest.approx(((w * nll).sum() / w.sum()).item(), rel=1e-5)
    unweighted = make_criterion(pts, sym, no_object_weight=1.0)(out, targets)["loss_ce"]
    assert unweighted.item() == pytest.approx(nll.mean().item(), rel=1e-5)


def test_num_boxes_uses_all_reduce_when_distributed(tmp_path):
    import torch.distributed as dist

    targets = [{"labels": torch.zeros(3)}, {"labels": torch.zeros(0)}]
    assert num_boxes_across_ranks(targets, torch.device("cpu")) == 3.0
    assert num_boxes_across_ranks([{"labels": torch.zeros(0)}], torch.device("cpu")) == 1.0  # clamped
    dist.init_process_group("gloo", init_method=f"file://{tmp_path / 'store'}", rank=0, world_size=1)
    try:
        assert num_boxes_across_ranks(targets, torch.device("cpu")) == 3.0
    finally:
        dist.destroy_process_group()


def test_criterion_gradients_and_bad_inputs(scene):
    targets, pts, sym = scene
    out = noisy_outputs(targets)
    for v in out.values():
        v.requires_grad_(True)
    make_criterion(pts, sym)(out, targets)["loss"].backward()
    assert all(torch.isfinite(v.grad).all() and v.grad.abs().sum() > 0 for v in out.values())
    with pytest.raises(ValueError, match="n_model_points"):
        SetCriterion(pts, sym, LossConfig(), num_classes=C)
    with pytest.raises(KeyError, match="pred_rotation"):
        make_criterion(pts, sym)({k: v for k, v in out.items() if k != "pred_rotation"}, targets)


def test_criterion_scores_query_selection_proposals_on_their_own(scene):
    """enc_outputs add class and box terms (suffix _enc) to the sum; perfect proposals have no box loss."""
    targets, pts, sym = scene
    crit = make_criterion(pts, sym)
    out = noisy_outputs(targets)
    base = crit(out, targets)
    perfect = perfect_outputs(targets)
    out["enc_outputs"] = {"pred_logits": perfect["pred_logits"], "pred_boxes": perfect["pred_boxes"]}
    losses = crit(out, targets)
    assert losses["loss_bbox_enc"] == 0 and losses["loss_giou_enc"].abs() < 1e-6 and losses["loss_ce_enc"] < 1e-3
    out["enc_outputs"] = {"pred_logits": out["pred_logits"], "pred_boxes": out["pred_boxes"]}  # the decoder's own outputs
    losses = crit(out, targets)
    for term in ("loss_ce", "loss_bbox", "loss_giou"):
        torch.testing.assert_close(losses[f"{term}_enc"], base[term])
    torch.testing.assert_close(losses["loss"], base["loss"] + base["loss_ce"] + base["loss_bbox"] + base["loss_giou"])
