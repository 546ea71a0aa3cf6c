"""Inference runtimes (yolopose.engine.runtime): torch, and OpenVINO on the CPU with its IR cache."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from yolopose import OUTPUT_KEYS, YOLOPose, get_config
from yolopose.engine import openvino_runtime
from yolopose.engine.openvino_runtime import OpenVINOYOLOPose, cached_ir, model_key
from yolopose.engine.runtime import build_runtime, resolve_runtime
from yolopose.models.inference import network_outputs, predict, resize_batch
from yolopose.precision import cpu_has_bf16

K = np.array([[300.0, 0, 64], [0, 300.0, 48], [0, 0, 1]])


@pytest.fixture(scope="module")
def cpu_model() -> YOLOPose:
    """The ``cpu`` preset (the shipped design: EfficientNet-Lite0, hybrid encoder, box features) at 96x128."""
    config = get_config("cpu")
    config.image_size = (96, 128)
    torch.manual_seed(0)
    return YOLOPose(config, class_names=[f"obj{i}" for i in range(1, 22)]).eval()


@pytest.fixture(scope="module")
def ir_cache(tmp_path_factory):
    return tmp_path_factory.mktemp("openvino_ir")


@pytest.fixture(scope="module")
def frames() -> np.ndarray:
    return np.random.default_rng(0).integers(0, 256, (2, 120, 160, 3), dtype=np.uint8)


def test_runtime_names_resolve_per_device():
    assert resolve_runtime("auto", "cpu") == "openvino"
    assert resolve_runtime("auto", "cuda") == "torch"
    assert resolve_runtime("torch", "cpu") == "torch"
    with pytest.raises(ValueError, match="runtime must be one of"):
        resolve_runtime("tensorrt", "cpu")
    with pytest.raises(ValueError, match="CPU only"):
        resolve_runtime("openvino", "cuda")


def test_torch_runtime_is_the_model_itself(cpu_model):
    assert build_runtime(cpu_model, "torch") is cpu_model


def test_fp32_graph_matches_torch(cpu_model, ir_cache, frames):
    """In float32 the OpenVINO graph (normalisation inside it) equals torch's eval-mode outputs."""
    net = OpenVINOYOLOPose(cpu_model, precision="fp32", num_threads=2, cache_dir=ir_cache)
    batch = resize_batch(list(frames), cpu_model.config.image_size)
    got, ref = network_outputs(net, batch), network_outputs(cpu_model, batch, precision="fp32")
    assert set(got) == set(OUTPUT_KEYS)
    for k in OUTPUT_KEYS:
        assert got[k].dtype == torch.float32 and got[k].shape == ref[k].shape, k
        np.testing.assert_allclose(got[k].numpy(), ref[k].numpy(), atol=2e-4, rtol=0, err_msg=k)
    assert sorted(net._requests) == [1, 2]  # a static-shape compile per batch size


@pytest.mark.skipif(not cpu_has_bf16(), reason="this CPU has no native bf16 (AMX / AVX-512 BF16)")
def test_bf16_graph_stays_close_to_fp32(cpu_model, ir_cache, frames):
    """bf16 everywhere (heads included) moves boxes and keypoints by well under a pixel at 640 px."""
    net = OpenVINOYOLOPose(cpu_model, precision="bf16", num_threads=2, cache_dir=ir_cache)
    batch = resize_batch(list(frames), cpu_model.config.image_size)
    got, ref = network_outputs(net, batch), network_outputs(cpu_model, batch, precision="fp32")
    for k, tol in (("pred_boxes", 2e-3), ("pred_keypoints", 2e-3), ("pred_translation", 2e-3)):
        assert float((got[k] - ref[k]).abs().max()) < tol, k
    probs = lambda out: out["pred_logits"].sigmoid()  # the cpu preset's focal classification
    assert float((probs(got) - probs(ref)).abs().max()) < 0.02


def test_predict_gives_the_same_detections_on_both_runtimes(cpu_model, ir_cache, frames):
    net = OpenVINOYOLOPose(cpu_model, precision="fp32", num_threads=1, cache_dir=ir_cache)
    ours, theirs = predict(net, frames[0], K, score_threshold=0.0), predict(cpu_model, frames[0], K, 0.0, "fp32")
    assert len(ours) == len(theirs) == cpu_model.config.num_queries
    for a, b in zip(ours, theirs):
        assert a.obj_id == b.obj_id and a.score == pytest.approx(b.score, abs=1e-4)
        np.testing.assert_allclose(a.bbox, b.bbox, atol=0.05)
        np.testing.assert_allclose(a.t, b.t, atol=1e-4)
    assert len(net.predict(frames[0], K, score_threshold=0.0)) == len(ours)
    with pytest.raises(ValueError, match="compiled for fp32"):
        predict(net, frames[0], K, precision="bf16")


def test_ir_cache_is_reused_and_keyed_by_the_weights(cpu_model, ir_cache, monkeypatch):
    hw = cpu_model.config.image_size
    first = cached_ir(cpu_model, hw, ir_cache)
    assert first.is_file() and first.with_suffix(".bin").is_file()

    def no_export(*args, **kwargs):
        raise AssertionError("a cache hit must not export again")

    monkeypatch.setattr("yolopose.engine.export.export_onnx", no_export)
    assert cached_ir(cpu_model, hw, ir_cache) == first
    other = YOLOPose(cpu_model.config, cpu_model.class_names).eval()
    assert model_key(other, hw) != model_key(cpu_model, hw)
    assert model_key(cpu_model, (64, 96)) != model_key(cpu_model, hw)


def test_bad_inputs_and_settings_are_refused(cpu_model, ir_cache):
    net = OpenVINOYOLOPose(cpu_model, precision="fp32", num_threads=1, cache_dir=ir_cache)
    assert net.num_threads == 1
    with pytest.raises(ValueError, match="uint8 \\(B, 96, 128, 3\\)"):
        net(np.zeros((1, 96, 128, 3), np.float32))
    with pytest.raises(ValueError, match="uint8 \\(B, 96, 128, 3\\)"):
        net(np.zeros((1, 3, 96, 128), np.uint8))
    with pytest.raises(ValueError, match="num_threads"):
        OpenVINOYOLOPose(cpu_model, num_threads=0, cache_dir=ir_cache)
    with pytest.raises(ValueError, match="precision must be one of"):
        OpenVINOYOLOPose(cpu_model, precision="fp16", cache_dir=ir_cache)


def test_bf16_is_refused_without_native_support(cpu_model, ir_cache, monkeypatch):
    monkeypatch.setattr(openvino_runtime, "cpu_has_bf16", lambda: False)
    with pytest.raises(ValueError, match="AMX or AVX-512 BF16"):
        OpenVINOYOLOPose(cpu_model, precision="bf16", cache_dir=ir_cache)


def test_threads_default_to_torchs(cpu_model, ir_cache):
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        assert OpenVINOYOLOPose(cpu_model, precision="fp32", cache_dir=ir_cache).num_threads == 1
    finally:
        torch.set_num_threads(threads)


def test_query_selection_graph_matches_torch(ir_cache, frames):
    """The encoder's top-k query selection (topk + gather) converts: the fp32 graph equals torch."""
    config = get_config("cpu")
    config.image_size, config.query_selection = (96, 128), True
    torch.manual_seed(0)
    model = YOLOPose(config).eval()
    with torch.no_grad():  # a random backbone's maps are ~1e-6 and alike at every position: make the tokens differ
        model.input_proj_c4.weight.mul_(1e5)
    net = OpenVINOYOLOPose(model, precision="fp32", num_threads=2, cache_dir=ir_cache)
    batch = resize_batch(list(frames), config.image_size)
    got, ref = network_outputs(net, batch), network_outputs(model, batch, precision="fp32")
    for k in OUTPUT_KEYS:
        np.testing.assert_allclose(got[k].numpy(), ref[k].numpy(), atol=2e-4, rtol=0, err_msg=k)
