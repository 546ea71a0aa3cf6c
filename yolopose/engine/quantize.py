"""``yolopose quantize``: post-training int8 quantisation of a checkpoint's OpenVINO IR with NNCF.

The float IR of the checkpoint (:func:`yolopose.engine.openvino_runtime.cached_ir`, float32, input
(B, 3, H, W) ImageNet-normalised at ``config.image_size``) goes through ``nncf.quantize`` with
calibration images of a BOP split (the protocol calibrates on ``val``): each image is resized
and normalised exactly as inference does (:func:`yolopose.imaging.resize_batch`,
:func:`yolopose.imaging.normalise`), and nncf collects the activation ranges of all of them
(``subset_size`` = the image count). The result is written as ``<prefix>.int8.xml/.bin`` with the
provenance ``<prefix>.int8.json`` (:mod:`yolopose.engine.int8`), by default beside the checkpoint,
where ``precision int8`` of the OpenVINO runtime finds it.

nncf runs with ``model_type=TRANSFORMER`` (its scheme for transformers: no quantisers in front
of the LayerNorms, SmoothQuant on the matmuls): without it the int8 graph of the shipped
checkpoint gave non-finite rotations on some test images. ``float_modules``
(:class:`yolopose.engine.options.QuantizeOptions`) keeps top-level modules of the network in
float (an nncf ignored scope on their ops, :func:`module_patterns`; e.g. ``rotest``), and
``float_depthwise`` (the default) the depthwise convolutions of the EfficientNet-Lite backbone,
where int8 cost the shipped checkpoint most of its accuracy loss. Their effect on the shipped
checkpoint is measured in benchmarks/results/int8_quantization.md.
nncf and OpenVINO are imported when :func:`quantize` runs.
"""

from __future__ import annotations

import json
import logging
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from yolopose.checkpoint_format import resolve_checkpoint
from yolopose.data.bop import BopDataset
from yolopose.engine.checkpoint import load
from yolopose.engine.int8 import FORMAT, FORMAT_VERSION, Int8Files, int8_files
from yolopose.engine.options import QuantizeOptions
from yolopose.imaging import normalise, resize_batch

DEPTHWISE = "GroupConvolution"  # OpenVINO's op of the depthwise (grouped) convolutions


@dataclass
class QuantizeResult:
    """What :func:`quantize` wrote: the three files, the provenance record and the seconds nncf took."""

    files: Int8Files
    provenance: dict
    seconds: float


def calibration_inputs(data: Path, split: str, images: int | None, image_hw: tuple[int, int],
                       progress: bool = True) -> list[np.ndarray]:
    """The network inputs of the first ``images`` images of ``data/split`` (None: all): one
    (1, 3, H, W) float32 ImageNet-normalised array per image, at ``image_hw``."""
    if images is not None and images < 1:
        raise ValueError(f"--images must be >= 1, got {images}")
    samples = list(BopDataset(data, split))[:images]
    if not samples:
        raise ValueError(f"{Path(data) / split} holds no images to calibrate on; render the protocol's val split "
                         "(yolopose.recipe.protocol) or pass another --split")
    return [normalise(resize_batch([s.load_image()], image_hw)).numpy()
            for s in tqdm(samples, desc="calibration images", unit="img", disable=not progress)]


def module_patterns(model, float_modules: tuple[str, ...] = ()) -> dict[str, str]:
    """Top-level module name -> regex of the IR op names of its ops.

    The ONNX export names an op after the modules called on the way to it: ``/model/<module>/...``
    where the network calls the module itself (``heads``, ``rotest``), ``/model/<child>/...`` or
    ``/model/<child>.<i>/...`` where it calls a method of the module that calls its children
    (the backbone's ``blocks.8``, the transformer's ``encoder.0``). A module's pattern takes its
    own name and its children's. Two modules may share a child's name (``heads`` and
    ``query_selection`` both have a ``class_head``); that is an error only for a module of
    ``float_modules``, whose ops the IR's names then cannot single out.
    """
    names = {name: [name, *(child for child, _ in module.named_children())] for name, module in model.named_children()}
    owners: dict[str, str] = {}
    for name, scopes in names.items():
        for scope in scopes:
            owner = owners.setdefault(scope, name)
            kept_float = sorted({owner, name} & set(float_modules)) if owner != name else []
            if kept_float:
                raise ValueError(f"--float {' '.join(kept_float)}: the op names of "
                                 f"modules {owner!r} and {name!r} share the scope {scope!r}, so the IR cannot tell "
                                 "their ops apart")
    return {name: "^/model/(?:" + "|".join(scopes) + r")(?:\.\d+)?/" for name, scopes in names.items()}


class MissingNNCF(ModuleNotFoundError):
    """NNCF is not installed; the message says how to install it."""


def import_nncf():
    """The ``nncf`` module, or :class:`MissingNNCF` (it is the ``int8`` extra)."""
    try:
        import nncf
    except ModuleNotFoundError as err:
        raise MissingNNCF("yolopose quantize needs NNCF, which is not installed: pip install -e '.[int8]' "
                          "in a checkout (or pip install 'nncf>=3.4')") from err
    return nncf


def ignored_scope(float_modules: tuple[str, ...], patterns: dict[str, str], op_names: list[str],
                  float_depthwise: bool = False):
    """The nncf ``IgnoredScope`` of the ops of top-level modules ``float_modules`` and, with
    ``float_depthwise``, of every grouped convolution (None: nothing ignored).

    ``patterns``: :func:`module_patterns`; ``op_names``: the IR's op names. A module none of whose
    ops the IR names by the pattern is an error (an ignored scope that matches nothing would
    silently quantise the module).
    """
    import re

    nncf = import_nncf()
    unknown = sorted(set(float_modules) - set(patterns))
    if unknown:
        raise ValueError(f"--float names no module of this network: {unknown}; its top-level modules are "
                         f"{list(patterns)}")
    unmatched = [m for m in float_modules if not any(re.search(patterns[m], n) for n in op_names)]
    if unmatched:
        raise ValueError(f"--float {' '.join(unmatched)}: the IR has no op named after these modules "
                         f"({', '.join(patterns[m] for m in unmatched)}); they hold no layer to keep in float")
    if not float_modules and not float_depthwise:
        return None
    return nncf.IgnoredScope(patterns=[patterns[m] for m in float_modules],
                             types=[DEPTHWISE] if float_depthwise else [], validate=False)


def _write(files: Int8Files, quantized, provenance: dict) -> None:
    """The graph, then its weights, then the provenance (the completion mark), each renamed into place."""
    import openvino as ov

    files.xml.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=files.xml.parent) as tmp:
        staged = Path(tmp) / "model.xml"
        ov.save_model(quantized, staged, compress_to_fp16=False)
        (Path(tmp) / "model.json").write_text(json.dumps(provenance, indent=1))
        files.json.unlink(missing_ok=True)  # a reader never pairs the new graph with the old provenance
        os.replace(staged.with_suffix(".bin"), files.bin)
        os.replace(staged, files.xml)
        os.replace(Path(tmp) / "model.json", files.json)


def quantize(options: QuantizeOptions) -> QuantizeResult:
    """Quantise the checkpoint's IR on the calibration split and write the int8 files (module docstring)."""
    import openvino as ov

    nncf = import_nncf()
    from nncf.common.logging import nncf_logger

    from yolopose.engine.openvino_runtime import cached_ir, model_key

    ckpt_path = resolve_checkpoint(options.checkpoint)
    ckpt = load(ckpt_path)
    hw = tuple(ckpt.config.image_size)
    graph = ov.Core().read_model(str(cached_ir(ckpt.model, hw)))
    float_modules = tuple(options.float_modules)
    scope = ignored_scope(float_modules, module_patterns(ckpt.model, float_modules),
                          [op.get_friendly_name() for op in graph.get_ops()], options.float_depthwise)
    inputs = calibration_inputs(Path(options.data), options.split, options.images, hw, options.progress)
    tic = time.perf_counter()
    level = nncf_logger.level
    nncf.set_log_level(logging.WARNING)  # not one INFO line per op of an ignored scope
    try:
        quantized = nncf.quantize(
            graph, nncf.Dataset(inputs), subset_size=len(inputs), target_device=nncf.TargetDevice.CPU,
            model_type=nncf.ModelType.TRANSFORMER,
            ignored_scope=scope, fast_bias_correction=options.fast_bias_correction)
    finally:
        nncf.set_log_level(level)
    seconds = time.perf_counter() - tic
    provenance = {
        "format": FORMAT, "format_version": FORMAT_VERSION,
        "model_key": model_key(ckpt.model, hw), "checkpoint": ckpt_path.name,
        "weights_sha256": json.loads(ckpt.json_path.read_text()).get("weights_sha256"),
        "image_hw": list(hw), "data": Path(options.data).resolve().name, "split": options.split,
        "images": len(inputs), "model_type": "transformer", "float_modules": list(options.float_modules),
        "float_depthwise": options.float_depthwise, "fast_bias_correction": options.fast_bias_correction,
        "nncf": nncf.__version__, "openvino": ov.__version__,
    }
    files = int8_files(options.out if options.out is not None else ckpt_path.with_suffix(""))
    _write(files, quantized, provenance)
    return QuantizeResult(files, provenance, seconds)
