"""YOLOPose checkpoints: safetensors + JSON round trip and clear errors for every broken part."""

from __future__ import annotations

import hashlib
import json
import re
import shutil
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file, save_file

from yolopose import OUTPUT_KEYS, CheckpointError, YOLOPose, get_config, load_checkpoint, save_checkpoint
from yolopose.checkpoint_format import LATEST, CheckpointNotFoundError, checkpoints_dir, resolve_checkpoint
from yolopose.engine.checkpoint import SCORE_THRESHOLD_KEY, checkpoint_paths
from yolopose.models.inference import DEFAULT_SCORE_THRESHOLD

NAMES = [f"{i:03d}_object" for i in range(1, 22)]


@pytest.fixture(scope="module")
def model() -> YOLOPose:
    torch.manual_seed(0)
    return YOLOPose(get_config("small"), class_names=NAMES).eval()


@pytest.fixture(scope="module")
def saved(model, tmp_path_factory) -> Path:
    prefix = tmp_path_factory.mktemp("ckpt") / "best"
    save_checkpoint(prefix, model, model.config, NAMES, "sha256:abc", metadata={"epoch": 3, "auc": 0.5})
    return prefix


@pytest.fixture
def copy(saved, tmp_path) -> Path:
    """A private copy of the saved checkpoint that a test may break."""
    for src in checkpoint_paths(saved):
        shutil.copy(src, tmp_path / src.name)
    return tmp_path / "best"


def outputs(m: YOLOPose, seed: int = 0) -> dict:
    x = torch.randn(1, 3, 64, 96, generator=torch.Generator().manual_seed(seed))
    with torch.no_grad():
        return m(x)


def test_round_trip_identical_outputs_without_unpickling(model, saved, monkeypatch):
    def no_pickle(*args, **kwargs):
        raise AssertionError("checkpoint loading must not unpickle")

    monkeypatch.setattr(torch, "load", no_pickle)
    ckpt = load_checkpoint(saved)
    assert ckpt.class_names == tuple(NAMES) and ckpt.models_hash == "sha256:abc"
    assert ckpt.metadata == {"epoch": 3, "auc": 0.5} and ckpt.config == model.config
    assert not ckpt.model.training
    ref, got = outputs(model), outputs(ckpt.model)
    for k in OUTPUT_KEYS:
        assert torch.equal(ref[k], got[k]), k


def test_path_forms(model, saved, tmp_path):
    weights, meta = checkpoint_paths(saved)
    assert (weights.name, meta.name) == ("best.safetensors", "best.json")
    for form in (weights, meta, str(saved)):
        assert checkpoint_paths(form) == (weights, meta)
    loaded = YOLOPose.from_pretrained(weights, device="cpu")
    assert loaded.class_names == tuple(NAMES)
    save_checkpoint(tmp_path, model, model.config, NAMES, "h")
    assert (tmp_path / "yolopose.safetensors").is_file() and (tmp_path / "yolopose.json").is_file()
    assert checkpoint_paths(tmp_path) == (tmp_path / "yolopose.safetensors", tmp_path / "yolopose.json")


def test_fp16_storage(model, saved, tmp_path):
    w16, _ = save_checkpoint(tmp_path / "half", model, model.config, NAMES, "h", fp16=True)
    w32, _ = checkpoint_paths(saved)
    assert w16.stat().st_size < 0.55 * w32.stat().st_size
    half = load_checkpoint(w16).model
    assert next(half.parameters()).dtype == torch.float32
    ref, got = outputs(model), outputs(half)
    torch.testing.assert_close(got["pred_boxes"], ref["pred_boxes"], atol=5e-3, rtol=0)


def test_save_validates_arguments(model, tmp_path):
    with pytest.raises(CheckpointError, match="21 strings"):
        save_checkpoint(tmp_path / "x", model, model.config, NAMES[:3], "h")
    with pytest.raises(CheckpointError, match="models_hash"):
        save_checkpoint(tmp_path / "x", model, model.config, NAMES, "")
    with pytest.raises(CheckpointError, match="differs from model.config"):
        save_checkpoint(tmp_path / "x", model, get_config("paper"), NAMES, "h")
    with pytest.raises(CheckpointError, match="JSON-serialisable"):
        save_checkpoint(tmp_path / "x", model, model.config, NAMES, "h", metadata={"bad": object()})


def test_missing_files(copy):
    weights, meta = checkpoint_paths(copy)
    weights.unlink()
    with pytest.raises(CheckpointError, match=f"{re.escape(str(weights))}.*does not exist"):
        load_checkpoint(copy)
    meta.unlink()
    with pytest.raises(CheckpointError, match=f"{re.escape(str(meta))}.*does not exist"):
        load_checkpoint(copy)


def test_truncated_weights(copy):
    weights, _ = checkpoint_paths(copy)
    weights.write_bytes(weights.read_bytes()[: weights.stat().st_size // 2])
    with pytest.raises(CheckpointError, match=f"{re.escape(str(weights))}: corrupt or truncated"):
        load_checkpoint(copy)
    weights.write_bytes(b"\xff" * 20)
    with pytest.raises(CheckpointError, match=f"{re.escape(str(weights))}: corrupt or truncated"):
        load_checkpoint(copy)


def test_modified_weights(copy):
    weights, _ = checkpoint_paths(copy)
    data = bytearray(weights.read_bytes())
    data[-100] ^= 0xFF  # inside the tensor data: still parses
    weights.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match=f"{re.escape(str(weights))}: sha256 does not match"):
        load_checkpoint(copy)


def rewrite_weights(prefix: Path, edit) -> Path:
    """Apply ``edit`` to the stored tensors and record the new file's sha256, as a consistent but wrong pair."""
    weights, meta = checkpoint_paths(prefix)
    tensors = load_file(weights)
    edit(tensors)
    save_file(tensors, weights)
    header = json.loads(meta.read_text())
    header["weights_sha256"] = hashlib.sha256(weights.read_bytes()).hexdigest()
    meta.write_text(json.dumps(header))
    return weights


def test_missing_unexpected_and_misshapen_tensors(copy):
    weights = rewrite_weights(copy, lambda t: t.pop("rotest.mlp.0.weight"))
    with pytest.raises(CheckpointError, match=rf"{re.escape(str(weights))}: 1 missing tensor.*rotest\.mlp\.0\.weight"):
        load_checkpoint(copy)
    rewrite_weights(copy, lambda t: t.update({"rotest.mlp.0.weight": torch.zeros(256, 64), "extra.bias": torch.zeros(3)}))
    with pytest.raises(CheckpointError, match=rf"{re.escape(str(weights))}: 1 unexpected tensor.*extra\.bias"):
        load_checkpoint(copy)
    rewrite_weights(copy, lambda t: (t.pop("extra.bias"), t.update({"query_embed.weight": torch.zeros(12, 128)})))
    with pytest.raises(CheckpointError, match=rf"{re.escape(str(weights))}: 1 tensor\(s\) have the wrong shape.*query_embed\.weight: \(12, 128\) != \(10, 128\)"):
        load_checkpoint(copy)


def edit_json(prefix: Path, edit) -> Path:
    _, meta = checkpoint_paths(prefix)
    header = json.loads(meta.read_text())
    edit(header)
    meta.write_text(json.dumps(header))
    return meta


@pytest.mark.parametrize(
    "edit,match",
    [
        (lambda h: h.pop("class_names"), "'class_names' is missing"),
        (lambda h: h.update(class_names=["a"]), "'class_names' must be 21 strings"),
        (lambda h: h.update(format_version=2), "format_version 2 is not supported"),
        (lambda h: h.update(format="other"), "not a YOLOPose checkpoint"),
        (lambda h: h.update(dtype="int8"), "dtype must be one of"),
        (lambda h: h.pop("models_hash"), "'models_hash' is missing"),
        (lambda h: h["config"].update(widget=3), "bad 'config'.*widget"),
        (lambda h: h.update(metadata=[1]), "'metadata' must be a dict"),
    ],
)
def test_bad_json_fields(copy, edit, match):
    meta = edit_json(copy, edit)
    with pytest.raises(CheckpointError, match=f"{re.escape(str(meta))}: .*{match}"):
        load_checkpoint(copy)


def test_config_that_does_not_fit_the_weights(copy):
    edit_json(copy, lambda h: h["config"].update(num_queries=12))
    weights, _ = checkpoint_paths(copy)
    with pytest.raises(CheckpointError, match=f"{re.escape(str(weights))}: .*wrong shape.*query_embed"):
        load_checkpoint(copy)


def test_json_that_is_not_json(copy):
    _, meta = checkpoint_paths(copy)
    meta.write_text("{truncated")
    with pytest.raises(CheckpointError, match=f"{re.escape(str(meta))}: not valid JSON"):
        load_checkpoint(copy)
    assert issubclass(CheckpointError, ValueError)


def test_convert_for_release_halves_the_size_and_keeps_the_outputs(model, saved, tmp_path, capsys):
    from yolopose.cli import main

    assert main(["convert", "--checkpoint", str(saved), "--out", str(tmp_path / "release")]) == 0
    assert "release.safetensors" in capsys.readouterr().out
    weights, header = checkpoint_paths(tmp_path / "release")
    assert weights.stat().st_size < 0.55 * checkpoint_paths(saved)[0].stat().st_size
    ckpt = load_checkpoint(tmp_path / "release")
    assert json.loads(header.read_text())["dtype"] == "float16"
    # the file read, whichever form --checkpoint took
    assert ckpt.metadata == {"epoch": 3, "auc": 0.5, "converted_from": str(checkpoint_paths(saved)[0])}
    assert ckpt.class_names == tuple(NAMES) and ckpt.models_hash == "sha256:abc"
    ref, got = outputs(model), outputs(ckpt.model)
    assert torch.allclose(ref["pred_boxes"], got["pred_boxes"], atol=5e-3)
    assert main(["convert", "--checkpoint", str(tmp_path / "none"), "--out", str(tmp_path / "x")]) == 2
    assert "no YOLOPose checkpoint at" in capsys.readouterr().err


# --- one resolver for every path that names a checkpoint -----------------------------------

@pytest.fixture(scope="module")
def run_folder(model, tmp_path_factory) -> Path:
    """A training run folder as ``yolopose train`` leaves it: two checkpoints, latest.txt naming the newer."""
    run = tmp_path_factory.mktemp("run")
    for iteration in (2, 4):
        folder = checkpoints_dir(run) / f"iter_{iteration:07d}"
        folder.mkdir(parents=True)
        save_checkpoint(folder, model, model.config, NAMES, "h", metadata={"iteration": iteration})
    (checkpoints_dir(run) / LATEST).write_text("iter_0000004\n")
    return run


def test_resolve_checkpoint_takes_every_form(saved, run_folder, model, tmp_path):
    weights, meta = checkpoint_paths(saved)
    for form in (weights, meta, saved, str(saved)):  # either file, the prefix, as str or Path
        assert resolve_checkpoint(form) == weights
    folder = checkpoints_dir(run_folder) / "iter_0000002"
    assert resolve_checkpoint(folder) == folder / "yolopose.safetensors"  # a checkpoint folder
    newest = checkpoints_dir(run_folder) / "iter_0000004" / "yolopose.safetensors"
    assert resolve_checkpoint(run_folder) == newest  # a run folder: the checkpoint latest.txt names
    assert resolve_checkpoint(None, default=saved) == weights  # the caller's default (e.g. a shipped file)
    assert resolve_checkpoint(folder, default=saved) == folder / "yolopose.safetensors"


def test_every_loader_takes_a_run_folder(run_folder, model):
    assert load_checkpoint(run_folder).metadata == {"iteration": 4}
    from_run = YOLOPose.from_pretrained(run_folder)
    ref, got = outputs(model), outputs(from_run)
    assert all(torch.equal(ref[k], got[k]) for k in OUTPUT_KEYS)


def test_a_missing_checkpoint_names_what_was_looked_for(saved, run_folder, tmp_path):
    prefix = tmp_path / "nothing"
    with pytest.raises(CheckpointNotFoundError) as err:
        resolve_checkpoint(prefix)
    text = str(err.value)
    assert f"{prefix}.safetensors does not exist; {prefix}.json does not exist" in text
    assert "read as a checkpoint file or prefix" in text
    assert "`yolopose train --out RUN`" in text and "benchmarks/" not in text  # an installed command
    assert isinstance(err.value, FileNotFoundError) and isinstance(err.value, CheckpointError)

    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(CheckpointNotFoundError, match=re.escape(
            f"read as a checkpoint folder (yolopose.safetensors + yolopose.json); it is no training run folder either "
            f"({empty / 'checkpoints' / 'latest.txt'} does not exist)")):
        resolve_checkpoint(empty)
    with pytest.raises(CheckpointNotFoundError, match=re.escape(f"the default checkpoint {prefix}")):
        resolve_checkpoint(None, default=prefix)
    with pytest.raises(CheckpointNotFoundError, match="no checkpoint given"):
        resolve_checkpoint(None)

    edited = tmp_path / "edited"
    shutil.copytree(run_folder, edited)
    (checkpoints_dir(edited) / LATEST).write_text("iter_0000009\n")
    with pytest.raises(CheckpointNotFoundError, match="names iter_0000009, which does not exist"):
        resolve_checkpoint(edited)
    shutil.rmtree(checkpoints_dir(edited) / "iter_0000004")
    (checkpoints_dir(edited) / LATEST).write_text("iter_0000004\n")
    (checkpoints_dir(edited) / "iter_0000004").mkdir()
    with pytest.raises(CheckpointNotFoundError, match=re.escape("read as the newest checkpoint of a training run")):
        resolve_checkpoint(edited)


def test_a_git_lfs_pointer_says_so(copy):
    weights, _ = checkpoint_paths(copy)
    weights.write_text("version https://git-lfs.github.com/spec/v1\noid sha256:0\nsize 1\n")
    with pytest.raises(CheckpointError, match="Git LFS pointer.*git lfs pull"):
        load_checkpoint(copy)


def test_the_calibrated_score_threshold_or_the_default(model, copy, tmp_path):
    assert load_checkpoint(copy).score_threshold == DEFAULT_SCORE_THRESHOLD == 0.5
    calibrated = tmp_path / "calibrated"
    save_checkpoint(calibrated, model, model.config, NAMES, "h", metadata={SCORE_THRESHOLD_KEY: 0.4})
    assert load_checkpoint(calibrated).score_threshold == 0.4
    save_checkpoint(calibrated, model, model.config, NAMES, "h", metadata={SCORE_THRESHOLD_KEY: "high"})
    with pytest.raises(CheckpointError, match="metadata 'score_threshold' must be a number in \\[0, 1\\), got 'high'"):
        load_checkpoint(calibrated).score_threshold


def test_the_shipped_checkpoint_stores_its_calibrated_threshold():
    shipped = Path(__file__).resolve().parents[1] / "assets" / "checkpoints" / "yolopose_cpu"
    header = json.loads(checkpoint_paths(shipped)[1].read_text())
    assert 0.0 <= header["metadata"][SCORE_THRESHOLD_KEY] < 1.0 != DEFAULT_SCORE_THRESHOLD
