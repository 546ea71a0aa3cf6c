"""yolopose quantize: the int8 IR beside a checkpoint, its provenance, and precision int8 on OpenVINO only.

A tiny ``cpu``-preset network (random weights, seeded) at the tiny dataset's 72x96 is quantised on
four images of the tiny dataset's ``test`` split (the mechanics need a handful of BOP images; the
protocol's ``val`` is for real checkpoints).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import openvino as ov
import pytest
import torch

from yolopose_data import tiny_dataset
from yolopose import OUTPUT_KEYS, YOLOPose
from yolopose.cli import build_parser, load_config, main
from yolopose.data.bop import BopDataset
from yolopose.engine.checkpoint import load, save
from yolopose.engine.int8 import files_beside
from yolopose.engine.openvino_runtime import OpenVINOYOLOPose, model_key
from yolopose.engine.options import TrainOptions
from yolopose.engine.runtime import build_runtime
from yolopose.imaging import resize_batch
from yolopose.models.inference import network_outputs, predict
from yolopose.precision import cpu_has_bf16, resolve_precision

CPU_TINY = ["image_size=[72,96]", "d_model=32", "dim_feedforward=64", "rotest_hidden=64", "head_hidden=32"]
CALIBRATION = 4  # images


@pytest.fixture(scope="module")
def tiny(tmp_path_factory, ycb_root) -> Path:
    return tiny_dataset(tmp_path_factory)


def _checkpoint(folder: Path, seed: int, *overrides: str) -> Path:
    config = load_config("cpu", [*CPU_TINY, *overrides])
    torch.manual_seed(seed)
    path = folder / "tiny"
    save(path, YOLOPose(config, [f"obj{i}" for i in range(1, 22)]), config,
         [f"obj{i}" for i in range(1, 22)], "untrained-test")
    return path


@pytest.fixture(scope="module")
def quantized(tiny, tmp_path_factory) -> Path:
    """The prefix of a tiny checkpoint with its int8 IR beside it (``yolopose quantize`` defaults)."""
    ckpt = _checkpoint(tmp_path_factory.mktemp("int8"), seed=0)
    assert main(["quantize", "--checkpoint", str(ckpt), "--data", str(tiny), "--split", "test",
                 "--images", str(CALIBRATION), "--no-progress"]) == 0
    return ckpt


@pytest.fixture(scope="module")
def calibration_batch(tiny) -> np.ndarray:
    samples = list(BopDataset(tiny, "test"))[:CALIBRATION]
    return resize_batch([s.load_image() for s in samples], (72, 96))


def _op_types(xml: Path) -> dict[str, list[str]]:
    """op type -> friendly names of the IR's ops of that type."""
    types: dict[str, list[str]] = {}
    for op in ov.Core().read_model(str(xml)).get_ops():
        types.setdefault(op.get_type_name(), []).append(op.get_friendly_name())
    return types


def test_quantize_writes_the_int8_ir_and_its_provenance_beside_the_checkpoint(quantized):
    files = files_beside(quantized)
    assert not files.missing()
    record = json.loads(files.json.read_text())
    model = load(quantized).model
    assert record["model_key"] == model_key(model, (72, 96))
    assert record["split"] == "test" and record["images"] == CALIBRATION and record["checkpoint"] == "tiny.safetensors"
    assert record["openvino"] == ov.__version__ and record["nncf"]
    assert len(_op_types(files.xml).get("FakeQuantize", [])) >= 20  # the convolutions and matmuls are quantised


def test_int8_outputs_stay_close_to_fp32_on_the_calibration_images(quantized, calibration_batch):
    """Every output of the int8 graph stays within a tenth of the spread (std over images and queries)
    of the fp32 graph's, and differs from it (the graph that runs is the quantised one). On this
    seeded network the largest errors are 1-3 % of the spread."""
    model = load(quantized).model
    net = OpenVINOYOLOPose(model, precision="int8", num_threads=1, checkpoint=quantized)
    assert net.precision == "int8" and net.float_precision == ("bf16" if cpu_has_bf16() else "fp32")
    got = network_outputs(net, calibration_batch)
    ref = network_outputs(OpenVINOYOLOPose(model, precision="fp32", num_threads=1), calibration_batch)
    assert set(got) == set(OUTPUT_KEYS)
    for key in ("pred_logits", "pred_boxes", "pred_keypoints", "pred_translation", "pred_rotation"):
        err, spread = float((got[key] - ref[key]).abs().max()), float(ref[key].std())
        assert err < 0.1 * spread, (key, err, spread)
    assert float((got["pred_boxes"] - ref["pred_boxes"]).abs().max()) > 1e-5
    K = np.array([[100.0, 0, 48], [0, 100.0, 36], [0, 0, 1]])
    assert len(predict(net, calibration_batch[0], K, score_threshold=0.0, precision="int8")) == 20


def _quantized_consumers(xml: Path) -> list[tuple[str, str]]:
    """(type, name) of the ops that take a FakeQuantize output (the layers that run in int8)."""
    return [(t.get_node().get_type_name(), t.get_node().get_friendly_name())
            for op in ov.Core().read_model(str(xml)).get_ops() if op.get_type_name() == "FakeQuantize"
            for t in op.output(0).get_target_inputs()]


def test_depthwise_convolutions_stay_float_unless_asked(quantized, tiny, tmp_path):
    default = _quantized_consumers(files_beside(quantized).xml)
    assert not [n for t, n in default if t == "GroupConvolution"]
    assert any(t == "Convolution" and n.startswith("/model/blocks.") for t, n in default)  # the pointwise ones
    assert json.loads(files_beside(quantized).json.read_text())["float_depthwise"] is True
    assert main(["quantize", "--checkpoint", str(quantized), "--data", str(tiny), "--split", "test", "--images", "2",
                 "--int8-depthwise", "--out", str(tmp_path / "all"), "--no-progress"]) == 0
    assert any(t == "GroupConvolution" for t, _ in _quantized_consumers(tmp_path / "all.int8.xml"))


def test_float_modules_stay_unquantised(quantized, tiny, tmp_path):
    """``--float``: no layer of the named modules takes a quantised input, the backbone included (the
    export names its ops after its children, ``/model/blocks.3/...``); the other modules stay int8."""
    ckpt = _checkpoint(tmp_path, seed=0)
    assert main(["quantize", "--checkpoint", str(ckpt), "--data", str(tiny), "--split", "test", "--images", "2",
                 "--float", "backbone", "rotest", "--out", str(tmp_path / "kept"), "--no-progress"]) == 0
    consumers = [n for _, n in _quantized_consumers(tmp_path / "kept.int8.xml")]
    kept = [n for n in consumers if n.startswith(("/model/rotest/", "/model/blocks.", "/model/conv_stem/"))]
    assert not kept, kept
    assert any(n.startswith("/model/heads/") for n in consumers) and any("/model/encoder." in n for n in consumers)
    assert json.loads((tmp_path / "kept.int8.json").read_text())["float_modules"] == ["backbone", "rotest"]
    assert len(files_beside(ckpt).missing()) == 3  # --out wrote elsewhere: nothing beside the checkpoint
    assert main(["quantize", "--checkpoint", str(ckpt), "--data", str(tiny), "--split", "test",
                 "--float", "rotset", "--no-progress"]) == 2  # a misspelt module is an error, not a no-op
    assert main(["quantize", "--checkpoint", str(ckpt), "--data", str(tiny), "--split", "test",
                 "--float", "query_embed", "--no-progress"]) == 2  # a module without layers in the graph too


def test_a_missing_int8_ir_says_how_to_make_it(tmp_path, capsys):
    ckpt = _checkpoint(tmp_path, seed=0)
    with pytest.raises(FileNotFoundError, match=r"tiny\.int8\.xml.*does not exist; run `yolopose quantize --checkpoint"):
        OpenVINOYOLOPose(load(ckpt).model, precision="int8", checkpoint=ckpt)
    from ycb_grasp.estimators import make_estimator

    with pytest.raises(FileNotFoundError, match="yolopose quantize"):
        make_estimator("yolopose", checkpoint=ckpt, precision="int8", support_plane=False)
    with pytest.raises(ValueError, match="pass the checkpoint"):
        OpenVINOYOLOPose(load(ckpt).model, precision="int8")


def test_query_selection_networks_quantise_unless_a_module_sharing_a_scope_stays_float(tiny, tmp_path, capsys):
    """``query_selection`` and ``heads`` both have a ``class_head``: quantising is fine, but neither can be
    kept float by name (the recipe's networks have query selection)."""
    ckpt = _checkpoint(tmp_path, 0, "query_selection=true")
    common = ["quantize", "--checkpoint", str(ckpt), "--data", str(tiny), "--split", "test", "--images", "2", "--no-progress"]
    assert main(common) == 0 and files_beside(ckpt).xml.exists()
    assert main([*common, "--float", "heads", "--out", str(tmp_path / "kept")]) == 2
    assert ("--float heads: the op names of modules 'query_selection' and 'heads' share the scope 'class_head'"
            in capsys.readouterr().err)
    assert main([*common, "--float", "rotest", "--out", str(tmp_path / "kept")]) == 0


def test_quantize_without_nncf_says_how_to_install_it(tiny, tmp_path, monkeypatch, capsys):
    import sys

    ckpt = _checkpoint(tmp_path, seed=0)
    monkeypatch.setitem(sys.modules, "nncf", None)  # `import nncf` raises ModuleNotFoundError
    assert main(["quantize", "--checkpoint", str(ckpt), "--data", str(tiny), "--split", "test", "--images", "2",
                 "--no-progress"]) == 2
    assert "needs NNCF, which is not installed: pip install -e '.[int8]'" in capsys.readouterr().err
    assert not files_beside(ckpt).xml.exists()


def test_an_int8_ir_of_other_weights_is_refused(quantized, tmp_path):
    other = _checkpoint(tmp_path, seed=1)  # same config and name, other weights
    for src, dst in zip(vars(files_beside(quantized)).values(), vars(files_beside(other)).values()):
        shutil.copy(src, dst)
    with pytest.raises(ValueError, match="quantised from other weights.*rerun `yolopose quantize"):
        OpenVINOYOLOPose(load(other).model, precision="int8", checkpoint=other)
    record = json.loads(files_beside(other).json.read_text())
    files_beside(other).json.write_text(json.dumps({**record, "format": "something-else"}))
    with pytest.raises(ValueError, match="not an int8 provenance file"):
        OpenVINOYOLOPose(load(other).model, precision="int8", checkpoint=other)


def test_int8_runs_on_openvino_only_and_never_trains(quantized, tiny, tmp_path, capsys):
    model = load(quantized).model
    with pytest.raises(ValueError, match="OpenVINO runtime only"):
        build_runtime(model, "torch", "int8", checkpoint=quantized)
    with pytest.raises(ValueError, match="OpenVINO runtime only"):
        resolve_precision("int8", "cpu")
    with pytest.raises(ValueError, match="OpenVINO runtime only"):
        predict(model, np.zeros((72, 96, 3), np.uint8), np.eye(3), precision="int8")
    from ycb_grasp.estimators import make_estimator

    with pytest.raises(ValueError, match="OpenVINO runtime only"):
        make_estimator("yolopose", checkpoint=quantized, runtime="torch", precision="int8")
    with pytest.raises(ValueError, match="OpenVINO runtime only"):
        TrainOptions(data=[tiny / "train"], out=tmp_path / "run", config=load_config("cpu", CPU_TINY),
                     precision="int8").validate()
    with pytest.raises(SystemExit):
        build_parser().parse_args(["train", "--data", "d", "--out", "o", "--precision", "int8"])
    assert "{auto,fp32,bf16}" in capsys.readouterr().err
    args = ["eval", "--data", str(tiny), "--checkpoint", str(quantized), "--max-images", "2", "--no-progress",
            "--precision", "int8"]
    assert main([*args, "--runtime", "torch", "--out", str(tmp_path / "torch")]) == 2
    assert "OpenVINO runtime only" in capsys.readouterr().err
    assert main([*args, "--runtime", "openvino", "--out", str(tmp_path / "ov")]) == 0
    report = json.loads((tmp_path / "ov" / "results.json").read_text())
    assert report["precision"] == "int8" and report["runtime"] == "openvino"
    assert report["float_precision"] == ("bf16" if cpu_has_bf16() else "fp32")
