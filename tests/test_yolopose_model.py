"""YOLOPose network: backbone names, parts, output contract, gradients, inference and ONNX."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from yolopose import OUTPUT_KEYS, Detection, YOLOPose, get_config
from yolopose.models.backbone import FrozenBatchNorm2d, ResNet, load_backbone_weights
from yolopose.models.heads import PredictionHeads
from yolopose.imaging import preprocess
from yolopose.models.inference import select
from yolopose.models.position_encoding import PositionEmbeddingSine
from yolopose.models.rotest import matrix_to_rotation_6d, rotation_6d_to_matrix
from yolopose.models.transformer import Transformer

@pytest.fixture(scope="module")
def small_model() -> YOLOPose:
    torch.manual_seed(0)
    return YOLOPose(get_config("small"), class_names=[f"obj{i}" for i in range(1, 22)]).eval()


@pytest.fixture(scope="module")
def paper_model() -> YOLOPose:
    torch.manual_seed(0)
    return YOLOPose(get_config("paper")).eval()


# ---------------------------------------------------------------- torchvision state dict layout

TV_DEPTHS = {"resnet18": ("basic", (2, 2, 2, 2)), "resnet34": ("basic", (3, 4, 6, 3)), "resnet50": ("bottleneck", (3, 4, 6, 3))}


def torchvision_resnet_keys(name: str) -> dict[str, tuple[int, ...]]:
    """Keys and shapes of torchvision.models.<name>().state_dict(), written from its architecture."""
    kind, depths = TV_DEPTHS[name]
    exp = 1 if kind == "basic" else 4
    keys: dict[str, tuple[int, ...]] = {}

    def bn(prefix: str, c: int) -> None:
        for k in ("weight", "bias", "running_mean", "running_var"):
            keys[f"{prefix}.{k}"] = (c,)
        keys[f"{prefix}.num_batches_tracked"] = ()

    keys["conv1.weight"] = (64, 3, 7, 7)
    bn("bn1", 64)
    cin = 64
    for i, planes in enumerate((64, 128, 256, 512)):
        for j in range(depths[i]):
            p = f"layer{i + 1}.{j}"
            if kind == "basic":
                keys[f"{p}.conv1.weight"] = (planes, cin, 3, 3)
                bn(f"{p}.bn1", planes)
                keys[f"{p}.conv2.weight"] = (planes, planes, 3, 3)
                bn(f"{p}.bn2", planes)
            else:
                keys[f"{p}.conv1.weight"] = (planes, cin, 1, 1)
                bn(f"{p}.bn1", planes)
                keys[f"{p}.conv2.weight"] = (planes, planes, 3, 3)
                bn(f"{p}.bn2", planes)
                keys[f"{p}.conv3.weight"] = (planes * exp, planes, 1, 1)
                bn(f"{p}.bn3", planes * exp)
            if j == 0 and (i > 0 or cin != planes * exp):
                keys[f"{p}.downsample.0.weight"] = (planes * exp, cin, 1, 1)
                bn(f"{p}.downsample.1", planes * exp)
            cin = planes * exp
    keys["fc.weight"] = (1000, cin)
    keys["fc.bias"] = (1000,)
    return keys


def fake_torchvision_state(name: str, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    state = {}
    for k, shape in torchvision_resnet_keys(name).items():
        if k.endswith("num_batches_tracked"):
            state[k] = torch.tensor(7)
        elif k.endswith("running_var"):
            state[k] = torch.rand(shape, generator=g) + 0.5
        else:
            state[k] = torch.randn(shape, generator=g) * 0.05
    return state


def test_torchvision_key_generator_matches_known_counts():
    keys = torchvision_resnet_keys("resnet50")
    assert len(keys) == 320
    assert keys["layer3.5.bn3.running_var"] == (1024,)
    assert keys["layer1.0.downsample.0.weight"] == (256, 64, 1, 1)
    assert keys["layer4.0.conv2.weight"] == (512, 512, 3, 3)
    assert len(torchvision_resnet_keys("resnet18")) == 122
    assert len(torchvision_resnet_keys("resnet34")) == 218
    assert "layer1.0.downsample.0.weight" not in torchvision_resnet_keys("resnet18")


@pytest.mark.parametrize("name,norm", [("resnet18", "frozen"), ("resnet18", "batch"), ("resnet34", "frozen"), ("resnet50", "frozen"), ("resnet50", "batch")])
def test_backbone_has_torchvision_names_and_loads_its_state(name, norm):
    net = ResNet(name, norm)
    expected = {k: s for k, s in torchvision_resnet_keys(name).items() if not k.startswith("fc.")}
    if norm == "frozen":
        expected = {k: s for k, s in expected.items() if not k.endswith("num_batches_tracked")}
    own = {k: tuple(v.shape) for k, v in net.state_dict().items()}
    assert own == expected
    state = fake_torchvision_state(name)
    net.load_torchvision_state_dict(state)
    loaded = net.state_dict()
    for k in ("conv1.weight", "layer4.1.bn2.running_var", "layer2.0.downsample.0.weight"):
        assert torch.equal(loaded[k], state[k])


def test_backbone_rejects_other_state_dicts():
    net = ResNet("resnet18", "frozen")
    state = fake_torchvision_state("resnet34")
    with pytest.raises(ValueError, match="not a torchvision resnet18 state dict"):
        net.load_torchvision_state_dict(state, source="r34.pth")
    state = fake_torchvision_state("resnet18")
    del state["layer3.1.conv2.weight"]
    with pytest.raises(ValueError, match=r"missing \['layer3.1.conv2.weight'\]"):
        net.load_torchvision_state_dict(state)


@pytest.mark.parametrize("preset,channels", [("small", 512), ("paper", 2048)])
def test_backbone_stride_32(preset, channels, small_model, paper_model):
    net = {"small": small_model, "paper": paper_model}[preset].backbone
    with torch.no_grad():
        out = net(torch.randn(1, 3, 96, 160))
    assert out.shape == (1, channels, 3, 5) and net.num_channels == channels


def test_frozen_backbone_freezes_stem_and_layer1_only():
    frozen = ResNet("resnet18", "frozen")
    trainable = {n for n, p in frozen.named_parameters() if p.requires_grad}
    assert trainable and all(n.startswith(("layer2", "layer3", "layer4")) for n in trainable)
    assert all(p.requires_grad for p in ResNet("resnet18", "batch").parameters())



@pytest.mark.parametrize("autocast", [False, True])
def test_stem_relu_after_the_max_pool_equals_torchvisions_order(autocast):
    """ResNet.forward_levels pools before the ReLU; values and every gradient equal conv-bn-relu-pool."""
    torch.manual_seed(0)
    net = ResNet("resnet18", "batch").train()
    x = torch.randn(2, 3, 64, 96)
    grad_out = torch.randn(2, 64, 16, 24, generator=torch.Generator().manual_seed(1))
    results = []
    for stem in ("ours", "torchvision"):
        net.zero_grad()
        with torch.autocast("cpu", torch.bfloat16, enabled=autocast):
            y = net.bn1(net.conv1(x))
            y = net.relu(net.maxpool(y)) if stem == "ours" else net.maxpool(net.relu(y))
        (y.float() * grad_out).sum().backward()
        results.append([y.detach().clone(), net.conv1.weight.grad.clone(), net.bn1.weight.grad.clone(), net.bn1.bias.grad.clone()])
    for ours, theirs in zip(*results):
        assert torch.equal(ours, theirs)
    with torch.no_grad():  # and forward_levels is that stem
        stem = net.relu(net.maxpool(net.bn1(net.conv1(x))))
        torch.testing.assert_close(net.forward_levels(x)[0], net.layer3(net.layer2(net.layer1(stem))))

def test_frozen_batchnorm_matches_batchnorm_eval():
    torch.manual_seed(0)
    bn = torch.nn.BatchNorm2d(8)
    bn.running_mean.normal_()
    bn.running_var.uniform_(0.5, 2.0)
    bn.weight.data.normal_()
    bn.bias.data.normal_()
    frozen = FrozenBatchNorm2d(8)
    frozen.load_state_dict(bn.state_dict())  # num_batches_tracked is dropped
    x = torch.randn(2, 8, 5, 5)
    torch.testing.assert_close(frozen(x), bn.eval()(x))


def test_backbone_weights_files(tmp_path):
    from safetensors.torch import save_file

    state = fake_torchvision_state("resnet18")
    save_file(state, tmp_path / "r18.safetensors")
    torch.save({"state_dict": state}, tmp_path / "r18.pth")
    for f in ("r18.safetensors", "r18.pth"):
        net = ResNet("resnet18", "frozen")
        load_backbone_weights(net, tmp_path / f)
        assert torch.equal(net.state_dict()["layer4.1.conv2.weight"], state["layer4.1.conv2.weight"])
    torch.save({"state_dict": state, "hook": Detection}, tmp_path / "code.pth")  # a pickled class
    with pytest.raises(ValueError, match="weights_only=True"):
        load_backbone_weights(ResNet("resnet18", "frozen"), tmp_path / "code.pth")
    (tmp_path / "bad.safetensors").write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{not json")
    with pytest.raises(ValueError, match="bad.safetensors is not a valid safetensors"):
        load_backbone_weights(ResNet("resnet18", "frozen"), tmp_path / "bad.safetensors")
    with pytest.raises(FileNotFoundError, match="missing.pth"):
        load_backbone_weights(ResNet("resnet18", "frozen"), tmp_path / "missing.pth")


# ---------------------------------------------------------------- positional encoding, transformer


def test_sine_position_encoding_values_and_mask():
    pe = PositionEmbeddingSine(num_pos_feats=16)
    mask = torch.zeros(1, 4, 6, dtype=torch.bool)
    pos = pe(mask)
    assert pos.shape == (1, 32, 4, 6)
    # channel 0 = sin(normalised y), channel 16 = sin(normalised x); y, x count from 1.
    torch.testing.assert_close(pos[0, 0, 2, 3], torch.tensor(math.sin(3 / 4 * 2 * math.pi)), atol=1e-5, rtol=0)
    torch.testing.assert_close(pos[0, 16, 2, 3], torch.tensor(math.sin(4 / 6 * 2 * math.pi)), atol=1e-5, rtol=0)
    # Padding on the right/bottom: the valid region is encoded as if it were the whole image.
    padded = torch.ones(1, 6, 9, dtype=torch.bool)
    padded[:, :4, :6] = False
    torch.testing.assert_close(pe(padded)[..., :4, :6], pos)


def test_transformer_outputs_every_layer_normed_and_ignores_padding():
    torch.manual_seed(0)
    tr = Transformer(d_model=32, n_heads=4, enc_layers=2, dec_layers=3, dim_feedforward=64, dropout=0.1).eval()
    src, pos, queries = torch.randn(2, 12, 32), torch.randn(2, 12, 32), torch.randn(5, 32)
    mask = torch.zeros(2, 12, dtype=torch.bool)
    mask[:, 8:] = True
    with torch.no_grad():
        hs = tr(src, pos, queries, mask)
        perturbed = src.clone()
        perturbed[:, 8:] += 10.0
        hs2 = tr(perturbed, pos, queries, mask)
    assert hs.shape == (3, 2, 5, 32)
    torch.testing.assert_close(hs.mean(-1), torch.zeros(3, 2, 5), atol=1e-5, rtol=0)  # final LayerNorm per layer
    torch.testing.assert_close(hs, hs2)



def test_cpu_training_attention_matches_multihead_attention_and_drops_weights():
    """Attention.attend (the CPU training path, numpy dropout masks) computes nn.MultiheadAttention."""
    from yolopose.models.transformer import Attention

    torch.manual_seed(0)
    layer = Attention(32, 4, dropout=0.1)
    q, k, v = torch.randn(2, 5, 32), torch.randn(2, 12, 32), torch.randn(2, 12, 32)
    mask = torch.zeros(2, 12, dtype=torch.bool)
    mask[1, 7:] = True
    layer.eval()
    with torch.no_grad():  # attn_dropout is off in eval mode: the same attention as torch's
        expected = layer.attn(q, k, v, key_padding_mask=mask, need_weights=False)[0]
        torch.testing.assert_close(layer.attend(q, k, v, mask), expected, rtol=1e-5, atol=1e-6)
    layer.train()
    torch.manual_seed(5)
    a = layer(q, q, k, v, mask)
    torch.manual_seed(5)
    b = layer(q, q, k, v, mask)
    assert torch.equal(a, b)  # the masks follow torch's seed (resumable)
    with torch.no_grad():
        torch.manual_seed(7)
        dropped = layer.attend(q, k, v, mask)
        k_padded = k.clone()
        k_padded[1, 7:] += 100.0
        torch.manual_seed(7)
        assert torch.equal(layer.attend(q, k_padded, v, mask), dropped)  # padded keys are still ignored
    assert not torch.allclose(dropped, expected)  # weights were dropped
    a.sum().backward()
    assert layer.attn.in_proj_weight.grad.abs().sum() > 0 and layer.attn.out_proj.weight.grad.abs().sum() > 0


def test_bf16_cpu_training_attention_runs_its_core_in_float32():
    """Without dropout, training under CPU bf16 autocast takes Attention.attend: the projections in
    bf16, softmax(QK^T)V in float32 (its CPU backward is faster), padded keys still ignored."""
    from yolopose.models.transformer import Attention

    torch.manual_seed(0)
    layer = Attention(32, 4, dropout=0.0).train()
    q, k, v = torch.randn(2, 5, 32), torch.randn(2, 12, 32), torch.randn(2, 12, 32)
    mask = torch.zeros(2, 12, dtype=torch.bool)
    mask[1, 7:] = True
    expected = layer.attn(q, k, v, key_padding_mask=mask, need_weights=False)[0]  # float32, torch's
    calls = []
    original = torch.nn.functional.scaled_dot_product_attention

    def spy(*args, **kwargs):
        calls.append(args[0].dtype)
        return original(*args, **kwargs)

    torch.nn.functional.scaled_dot_product_attention = spy
    try:
        with torch.autocast("cpu", dtype=torch.bfloat16):
            out = layer.attend(q, k, v, mask)
            k_padded = k.clone()
            k_padded[1, 7:] += 100.0
            padded = layer.attend(q, k_padded, v, mask)
    finally:
        torch.nn.functional.scaled_dot_product_attention = original
    assert calls == [torch.float32, torch.float32]
    torch.testing.assert_close(out.float(), expected, rtol=0.05, atol=0.05)  # bf16 projections
    torch.testing.assert_close(padded, out)
    out.float().sum().backward()
    assert layer.attn.in_proj_weight.grad.abs().sum() > 0


# ---------------------------------------------------------------- heads and RotEst


def test_heads_parametrisation():
    heads = PredictionHeads(d_model=16, hidden=8, num_layers=3, num_logits=5, num_keypoints=32)
    with torch.no_grad():
        heads.keypoint_head.layers[-1].bias.fill_(-2.0)
        heads.translation_head.layers[-1].bias.fill_(-50.0)
        out = heads(torch.randn(3, 7, 16))
    assert out["pred_logits"].shape == (3, 7, 5)
    assert out["pred_keypoints"].shape == (3, 7, 32, 2)
    assert (out["pred_keypoints"] < 0).all()  # linear: keypoints may leave the image
    assert (out["pred_translation"][..., 2] > 0).all()  # softplus depth stays positive
    assert ((out["pred_boxes"] >= 0) & (out["pred_boxes"] <= 1)).all()


def test_rotation_6d_gram_schmidt():
    torch.manual_seed(0)
    R = rotation_6d_to_matrix(torch.randn(4, 5, 6, dtype=torch.float64))
    assert R.shape == (4, 5, 3, 3)
    torch.testing.assert_close(R.transpose(-1, -2) @ R, torch.eye(3, dtype=torch.float64).expand(4, 5, 3, 3))
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(4, 5, dtype=torch.float64))
    torch.testing.assert_close(rotation_6d_to_matrix(matrix_to_rotation_6d(R)), R)
    # the first column is the normalised first 3-vector
    d6 = torch.tensor([2.0, 0, 0, 1, 3, 0])
    torch.testing.assert_close(rotation_6d_to_matrix(d6), torch.eye(3))


# ---------------------------------------------------------------- full model


def check_outputs(out: dict, B: int, N: int, C: int, K: int) -> None:
    shapes = {"pred_logits": (B, N, C + 1), "pred_boxes": (B, N, 4), "pred_translation": (B, N, 3),
              "pred_keypoints": (B, N, K, 2), "pred_rotation": (B, N, 3, 3)}
    assert {k: tuple(out[k].shape) for k in OUTPUT_KEYS} == shapes
    for aux in out.get("aux_outputs", []):  # training mode only
        assert {k: tuple(aux[k].shape) for k in aux} == shapes


@pytest.mark.parametrize("preset", ["small", "paper"])
def test_output_contract(preset, small_model, paper_model):
    model = {"small": small_model, "paper": paper_model}[preset]
    cfg = model.config
    with torch.no_grad():
        out = model.train()(torch.randn(2, 3, 128, 160))
    model.eval()
    check_outputs(out, 2, cfg.num_queries, cfg.num_classes, cfg.num_keypoints)
    assert len(out["aux_outputs"]) == cfg.dec_layers - 1


def test_eval_mode_runs_the_heads_on_the_last_layer_only():
    """Without dropout, eval mode gives the training-mode outputs of the last layer, no aux outputs."""
    cfg = get_config("small")
    cfg.dropout = cfg.rotest_dropout = 0.0
    cfg.backbone_norm = "frozen"
    torch.manual_seed(0)
    model, x = YOLOPose(cfg), torch.randn(2, 3, 128, 160)
    with torch.no_grad():
        full, inference = model.train()(x), model.eval()(x)
    assert len(full["aux_outputs"]) == cfg.dec_layers - 1 and set(inference) == set(OUTPUT_KEYS)
    for k in OUTPUT_KEYS:
        torch.testing.assert_close(inference[k], full[k])


def test_no_aux_outputs_without_aux_loss():
    cfg = get_config("small")
    cfg.loss.aux_loss = False
    with torch.no_grad():
        out = YOLOPose(cfg).eval()(torch.randn(1, 3, 64, 64))
    assert set(out) == set(OUTPUT_KEYS)


def test_paper_preset_at_640x480(paper_model):
    with torch.no_grad():
        out = paper_model(torch.randn(1, 3, 480, 640))
    check_outputs(out, 1, 20, 21, 32)


def test_heads_run_in_full_precision_under_bf16_autocast(small_model):
    # predict() uses bf16 autocast on CUDA; CPU autocast exercises the same code path here.
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        out = small_model(torch.randn(1, 3, 64, 64))
    assert all(out[k].dtype == torch.float32 for k in OUTPUT_KEYS)
    R = out["pred_rotation"]
    torch.testing.assert_close(R.transpose(-1, -2) @ R, torch.eye(3).expand_as(R), atol=1e-5, rtol=0)


def test_mask_forward(small_model):
    x = torch.randn(2, 3, 128, 160)
    mask = torch.zeros(2, 128, 160, dtype=torch.bool)
    mask[1, :, 96:] = True
    with torch.no_grad():
        out = small_model(x, mask)
    assert all(torch.isfinite(out[k]).all() for k in OUTPUT_KEYS)
    with pytest.raises(ValueError, match="bool"):
        small_model(x, mask.float())
    with pytest.raises(ValueError, match="every pixel"):
        small_model(x, torch.ones_like(mask))


def test_forward_rejects_bad_images(small_model):
    with pytest.raises(ValueError, match=r"\(B, 3, H, W\)"):
        small_model(torch.randn(3, 128, 160))
    with pytest.raises(ValueError, match="float"):
        small_model(torch.zeros(1, 3, 64, 64, dtype=torch.uint8))
    with pytest.raises(ValueError, match="32x32"):
        small_model(torch.randn(1, 3, 16, 64))


@pytest.mark.parametrize("preset", ["small", "paper"])
def test_gradient_reaches_every_trainable_parameter(preset):
    torch.manual_seed(0)
    model = YOLOPose(get_config(preset)).train()
    out = model(torch.randn(1, 3, 64, 64))
    total = sum(out[k].sum() for k in OUTPUT_KEYS) + sum(a[k].sum() for a in out["aux_outputs"] for k in OUTPUT_KEYS)
    total.backward()
    no_grad = [n for n, p in model.named_parameters() if p.requires_grad and (p.grad is None or not p.grad.abs().sum() > 0)]
    # DETR's first decoder self-attention sees the all-zero decoder input: its values are the
    # (zero-initialised) bias, so these weights start with an exactly zero gradient.
    assert no_grad == [f"transformer.decoder.0.self_attn.{n}" for n in ("attn.in_proj_weight", "attn.out_proj.weight", "norm.weight")]
    parts = {n.split(".")[0] for n, p in model.named_parameters() if p.requires_grad}
    assert parts == {"backbone", "input_proj", "query_embed", "transformer", "heads", "rotest"}
    frozen = [n for n, p in model.named_parameters() if not p.requires_grad]
    assert all(n.startswith(("backbone.conv1", "backbone.layer1")) for n in frozen)
    assert bool(frozen) == (model.config.backbone_norm == "frozen")


def test_rotest_input_is_not_detached(small_model):
    model = YOLOPose(small_model.config).train()
    model(torch.randn(1, 3, 64, 64))["pred_rotation"].sum().backward()
    assert model.heads.keypoint_head.layers[0].weight.grad.abs().sum() > 0
    assert model.heads.class_head.layers[0].weight.grad is None


# ---------------------------------------------------------------- inference


K_640 = np.array([[1066.8, 0.0, 312.99], [0.0, 1067.5, 241.31], [0.0, 0.0, 1.0]])



def test_normalise_takes_arrays_and_tensors_and_keeps_the_layout_asked_for():
    from yolopose.imaging import IMAGENET_MEAN, IMAGENET_STD, normalise

    batch = np.random.default_rng(0).integers(0, 256, (2, 6, 8, 3), dtype=np.uint8)
    expected = torch.from_numpy((batch.astype(np.float32) / 255.0 - IMAGENET_MEAN) / IMAGENET_STD).permute(0, 3, 1, 2)
    plain = normalise(batch)
    assert plain.shape == (2, 3, 6, 8) and plain.dtype == torch.float32 and plain.is_contiguous()
    torch.testing.assert_close(plain, expected, rtol=0, atol=1e-6)
    channels_last = normalise(torch.from_numpy(batch), torch.channels_last)
    assert channels_last.is_contiguous(memory_format=torch.channels_last) and torch.equal(channels_last, plain)
    with pytest.raises(ValueError, match="uint8"):
        normalise(batch.astype(np.float32))
    with pytest.raises(ValueError, match=r"\(B, h, w, 3\)"):
        normalise(batch[0])

def test_select_postprocessing():
    logits = torch.full((2, 3, 5), -10.0)
    logits[0, 1, 2] = 10.0  # confident class 2
    logits[0, 2, 4] = 10.0  # confident no-object
    logits[1, 0, 0], logits[1, 0, 4] = 5.0, 6.0  # no-object wins, but class 0 still has p ~ 0.27
    (idx0, lab0, sc0), (idx1, lab1, sc1) = select(logits, 0.2)
    assert idx0.tolist() == [1] and lab0.tolist() == [2] and sc0.item() == pytest.approx(1.0, abs=1e-6)
    assert idx1.tolist() == [0] and lab1.tolist() == [0]
    assert sc1.item() == pytest.approx(math.exp(5) / (math.exp(5) + math.exp(6) + 3 * math.exp(-10)), rel=1e-5)
    assert select(logits, 0.3)[1][0].numel() == 0
    # a class known to be present: its most probable query joins, under that class, when above the threshold
    logits[0, 0, 3], logits[0, 0, 1] = 1.0, 1.5  # query 0: class 1 first (p ~ 0.62), class 3 second (p ~ 0.38)
    (idx0, lab0, sc0), (idx1, lab1, _) = select(logits, 0.2, classes=[3, 0])
    p3 = math.exp(1.0) / (math.exp(1.0) + math.exp(1.5) + 3 * math.exp(-10))
    assert idx0.tolist() == [0, 1, 0] and lab0.tolist() == [1, 2, 3] and sc0[2].item() == pytest.approx(p3, rel=1e-5)
    assert idx1.tolist() == [0] and lab1.tolist() == [0]  # class 0 is query 0's best already: nothing added
    assert select(logits, 0.4, classes=[3, None])[0][1].tolist() == [1, 2]  # p3 < 0.4: not added


def test_predict_decodes_outputs_in_original_pixels(small_model):
    from yolopose.pose_coding import focal_ratio

    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    dets = small_model.predict(img, K_640, score_threshold=0.0, precision="fp32")
    assert len(dets) == small_model.config.num_queries and all(isinstance(d, Detection) for d in dets)
    with torch.no_grad():
        out = small_model(preprocess([img], small_model.config.image_size))
    scores, labels = out["pred_logits"][0].softmax(-1)[:, :-1].max(-1)
    for q, d in enumerate(dets):
        assert d.obj_id == labels[q].item() + 1 and d.name == f"obj{d.obj_id}"
        assert d.score == pytest.approx(scores[q].item(), rel=1e-5)
        assert d.bbox.shape == (4,) and d.bbox[0] <= d.bbox[2] and d.bbox[1] <= d.bbox[3]
        np.testing.assert_allclose(d.keypoints, out["pred_keypoints"][0, q].numpy() * [640, 480], rtol=1e-5)
        np.testing.assert_allclose(d.R @ d.R.T, np.eye(3), atol=1e-5)
        uvw = K_640 @ d.t  # the translation re-projects to the predicted centre at the predicted depth
        code = out["pred_translation"][0, q].double().numpy()
        depth = code[2] * float(focal_ratio(torch.as_tensor(K_640), (480, 640)))  # the YCB-V camera's depth, rescaled
        np.testing.assert_allclose([uvw[0] / uvw[2] / 640, uvw[1] / uvw[2] / 480, d.t[2]], [*code[:2], depth], rtol=1e-5)
    assert small_model.training is False


def test_predict_names_queries_and_adds_a_known_class(small_model):
    from yolopose.models.inference import predict

    img = np.random.default_rng(0).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    plain = predict(small_model, img, K_640, score_threshold=0.0, precision="fp32")
    n = small_model.config.num_queries
    assert [d.query for d in plain] == list(range(n))
    with torch.no_grad():
        probs = small_model(preprocess([img], small_model.config.image_size))["pred_logits"][0].softmax(-1)[:, :-1]
    unlabelled = sorted(set(range(probs.shape[1])) - set(probs.argmax(-1).tolist()))
    c = unlabelled[0]  # no query's best class: its most probable query joins as a second detection
    dets = predict(small_model, img, K_640, score_threshold=0.0, precision="fp32", classes=[c + 1])
    extra = dets[-1]
    assert len(dets) == n + 1 and extra.obj_id == c + 1 and extra.query == int(probs[:, c].argmax())
    assert extra.score == pytest.approx(float(probs[extra.query, c]), rel=1e-5)
    np.testing.assert_allclose(extra.t, dets[extra.query].t)  # the same query's pose
    with pytest.raises(ValueError, match="one obj_id .* per image"):
        predict(small_model, [img, img], K_640, classes=[c + 1])


def test_predict_batches_and_sizes(small_model):
    rng = np.random.default_rng(1)
    a = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    b = rng.integers(0, 256, (240, 320, 3), dtype=np.uint8)
    K_320 = K_640 * [[0.5], [0.5], [1.0]]
    batched = small_model.predict([a, b], [K_640, K_320], score_threshold=0.0, precision="fp32")
    assert len(batched) == 2
    single = small_model.predict(b, K_320, score_threshold=0.0, precision="fp32")
    np.testing.assert_allclose(batched[1][0].t, single[0].t, rtol=1e-4)
    stacked = small_model.predict(np.stack([a, a]), K_640, score_threshold=0.0)
    np.testing.assert_allclose(stacked[0][3].keypoints, stacked[1][3].keypoints, rtol=1e-4)
    assert small_model.predict(a, K_640, score_threshold=0.999) == []


@pytest.mark.parametrize(
    "images,K,match",
    [
        (np.zeros((480, 640, 3), np.float32), K_640, "uint8"),
        (np.zeros((480, 640), np.uint8), K_640, r"\(H, W, 3\)"),
        (np.zeros((480, 640, 4), np.uint8), K_640, "RGB"),
        ([], K_640, "non-empty"),
        (np.zeros((480, 640, 3), np.uint8), np.eye(4), r"K must be \(3, 3\)"),
        ([np.zeros((48, 64, 3), np.uint8)] * 2, np.stack([K_640] * 3), "one \\(3, 3\\) per image"),
        (np.zeros((480, 640, 3), np.uint8), np.full((3, 3), np.nan), "pinhole"),
    ],
)
def test_predict_rejects_bad_input(small_model, images, K, match):
    with pytest.raises(ValueError, match=match):
        small_model.predict(images, K)


def test_predict_rejects_bad_threshold(small_model):
    with pytest.raises(ValueError, match="score_threshold"):
        small_model.predict(np.zeros((48, 64, 3), np.uint8), K_640, score_threshold=1.5)


# ---------------------------------------------------------------- ONNX


def test_onnx_matches_eager(small_model, tmp_path):
    from yolopose.engine.export import OnnxYOLOPose, export_onnx

    path = export_onnx(small_model, tmp_path / "small.onnx", image_hw=(96, 128))
    session = OnnxYOLOPose(path, num_threads=2)
    x = torch.randn(2, 3, 96, 128)  # exported at batch 1: the batch axis is dynamic
    with torch.no_grad():
        ref = small_model(x)
    got = session(x.numpy())
    for k in OUTPUT_KEYS:
        np.testing.assert_allclose(got[k], ref[k].numpy(), atol=1e-4, rtol=0, err_msg=k)
    with pytest.raises(ValueError, match="float32"):
        session(np.zeros((1, 3, 240, 320), np.float32))


# ---------------------------------------------------------------- query selection (RT-DETR, an option)


def query_selection_config():
    cfg = get_config("cpu")
    cfg.query_selection, cfg.image_size = True, (128, 160)
    return cfg


def test_query_selection_picks_the_most_confident_tokens_and_starts_at_their_anchors():
    from yolopose.models.query_selection import QuerySelection, anchor_logits

    torch.manual_seed(0)
    qs = QuerySelection(d_model=16, num_queries=3, num_logits=5, class_loss="focal", class_prior=0.01)
    memory = torch.zeros(2, 4 * 6, 16)
    hot = [[7, 0, 23], [5, 11, 12]]  # the tokens that carry the class head's feature, by image
    with torch.no_grad():
        qs.enc_output[0].weight.copy_(torch.eye(16))
        qs.enc_output[0].bias.zero_()
        qs.class_head.weight.zero_()
        qs.class_head.weight[2, 0] = 1.0  # class 2 reads feature 0
        for b, tokens in enumerate(hot):
            for rank, t in enumerate(tokens):
                memory[b, t, 0], memory[b, t, 1] = 3.0 - rank, -(3.0 - rank)  # zero mean, so LayerNorm keeps the order
        padding = torch.zeros(2, 24, dtype=torch.bool)
        padding[1, 11] = True  # a padded token is never chosen
        tgt, query_pos, reference, proposals = qs(memory, (4, 6), padding)
    anchors = anchor_logits(4, 6, torch.device("cpu")).sigmoid()
    assert tgt.shape == query_pos.shape == (2, 3, 16) and reference.shape == (2, 3, 4)
    assert proposals["pred_logits"].shape == (2, 3, 5)
    chosen = [[int(i) for i in (anchors[:, None, :2] - reference[b, None, :, :2]).abs().sum(-1).argmin(0)] for b in range(2)]
    assert chosen[0] == hot[0] and chosen[1][:2] == [5, 12]  # confidence order; padding skipped
    torch.testing.assert_close(proposals["pred_boxes"][0], anchors[hot[0]])  # zero-initialised refinement
    torch.testing.assert_close(anchors[6 + 1], torch.tensor([1.5 / 6, 1.5 / 4, 0.1, 0.1]))  # row-major cell centres
    assert not tgt.requires_grad and not reference.requires_grad
    with pytest.raises(ValueError, match="at least num_queries=3 tokens"):
        qs(torch.zeros(1, 2, 16), (1, 2))


def test_query_selection_model_trains_its_proposals_and_refines_their_boxes():
    torch.manual_seed(0)
    model = YOLOPose(query_selection_config()).train()
    assert not hasattr(model, "query_embed")
    out = model(torch.randn(2, 3, 128, 160))
    assert set(out["enc_outputs"]) == {"pred_logits", "pred_boxes"} and out["enc_outputs"]["pred_boxes"].shape == (2, 20, 4)
    (out["enc_outputs"]["pred_logits"].sum() + out["enc_outputs"]["pred_boxes"].sum() + out["pred_boxes"].sum()).backward()
    for part in ("enc_output", "class_head", "bbox_head.layers.2", "query_pos_head"):
        grads = [p.grad for n, p in model.query_selection.named_parameters() if n.startswith(part)]
        assert grads and all(g is not None and g.abs().sum() > 0 for g in grads), part
    with torch.no_grad():  # with a zero box head the decoder's boxes are its reference boxes, the proposals
        model.heads.bbox_head.layers[-1].weight.zero_()
        model.heads.bbox_head.layers[-1].bias.zero_()
        out = model(torch.randn(1, 3, 128, 160))
        torch.testing.assert_close(out["pred_boxes"], out["enc_outputs"]["pred_boxes"], rtol=1e-4, atol=1e-5)
        assert set(model.eval()(torch.randn(1, 3, 128, 160))) == set(OUTPUT_KEYS)  # eval: the contract's keys only


def test_query_selection_needs_the_hybrid_encoder():
    cfg = get_config("small")
    cfg.query_selection = True
    with pytest.raises(ValueError, match="query_selection=true needs hybrid_encoder=true"):
        YOLOPose(cfg)


def test_box_anchored_translation_starts_at_the_box_centre_and_follows_it():
    heads = PredictionHeads(d_model=16, hidden=8, num_layers=3, num_logits=5, num_keypoints=32, translation_anchor="box")
    hs = torch.randn(2, 3, 16)
    out = heads(hs)
    torch.testing.assert_close(out["pred_translation"][..., :2], out["pred_boxes"][..., :2])
    with torch.no_grad():
        heads.translation_head.layers[-1].bias[:2] = torch.tensor([0.5, -0.25])
        out = heads(hs)
    box = out["pred_boxes"]
    torch.testing.assert_close(out["pred_translation"][..., :2], box[..., :2] + box[..., 2:] * torch.tensor([0.5, -0.25]))
    with pytest.raises(ValueError, match="translation_anchor must be one of"):
        PredictionHeads(16, 8, 3, 5, 32, translation_anchor="corner")


def test_translation_box_input_starts_as_the_plain_head_and_reads_the_detached_box_and_classes():
    torch.manual_seed(0)
    plain = PredictionHeads(16, 8, 3, 5, 32, class_prior=0.01, translation_anchor="box")
    heads = PredictionHeads(16, 8, 3, 5, 32, class_prior=0.01, translation_anchor="box",
                            translation_box_input=True, class_loss="focal")
    heads.load_state_dict(plain.state_dict(), strict=False)
    hs = torch.randn(2, 3, 16, requires_grad=True)
    torch.testing.assert_close(heads(hs)["pred_translation"], plain(hs)["pred_translation"])  # zero last layer
    with torch.no_grad():
        heads.translation_box_embed.layers[-1].weight.normal_()
    out = heads(hs)
    assert not torch.allclose(out["pred_translation"], plain(hs)["pred_translation"])
    # the translation term reaches the embedding but neither the box head nor the class head
    out["pred_translation"][..., 2].sum().backward()
    assert heads.translation_box_embed.layers[0].weight.grad.abs().sum() > 0
    assert heads.bbox_head.layers[0].weight.grad is None and heads.class_head.layers[0].weight.grad is None
    softmax = PredictionHeads(16, 8, 3, 6, 32, translation_box_input=True, class_loss="softmax")
    assert softmax.translation_box_embed.layers[0].in_features == 4 + 5  # the no-object entry dropped
