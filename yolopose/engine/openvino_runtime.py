"""OpenVINO inference of a YOLOPose network on the CPU: bfloat16 on AMX, the estimator's fast path.

The network is exported to ONNX (:func:`yolopose.engine.export.export_onnx`, the five final
outputs), converted to OpenVINO IR once and cached in ``<user cache>/yolopose/openvino/<key>``
(key: SHA-256 of the weights, the config, the input size and the OpenVINO version), then compiled
for the CPU with the latency hint. ``precision`` ``auto`` is bf16 where the CPU runs it natively
(:func:`yolopose.precision.cpu_has_bf16`), else fp32.

Unlike torch's autocast, OpenVINO's bf16 covers every layer, the heads and RotEst included (its
Python API offers no per-layer precision); its effect on the outputs of held-out images is in
docs/yolopose.md#speed. ``precision="fp32"`` runs the graph in float32 (outputs equal torch's
to ~1e-5). ``precision="int8"`` runs the post-training quantised IR that ``yolopose quantize``
wrote beside the checkpoint (:mod:`yolopose.engine.int8`; the ``checkpoint`` argument says
where): int8 where NNCF quantised a layer, and the layers it left in float in bf16 where the
CPU has it natively, else fp32.

Threads: ``num_threads`` None = ``torch.get_num_threads()`` when the runtime is built, so the
settings of :func:`torch.set_num_threads` / ``OMP_NUM_THREADS`` hold for both runtimes.
OpenVINO's threads (TBB) are not pinned to cores (``ENABLE_CPU_PINNING`` off): the process
shares its cores with MuJoCo and evaluation workers.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np
import torch

from yolopose.imaging import IMAGENET_MEAN, IMAGENET_STD
from yolopose.models.inference import DEFAULT_SCORE_THRESHOLD, predict
from yolopose.models.model import OUTPUT_KEYS, YOLOPose
from yolopose.paths import user_cache
from yolopose.precision import INT8, cpu_has_bf16, resolve_inference_precision

#: OpenVINO's names of the two float inference precisions.
_OV_PRECISION = {"bf16": "bf16", "fp32": "f32"}


def _resolve(precision: str) -> str:
    """An inference precision on OpenVINO (``auto``/``fp32``/``bf16``/``int8``) -> ``fp32``, ``bf16``
    or ``int8``; bf16 runs only where the CPU has it natively."""
    resolved = resolve_inference_precision(precision, "openvino", "cpu")
    if resolved == "bf16" and not cpu_has_bf16():
        raise ValueError("OpenVINO runs bf16 only on CPUs with AMX or AVX-512 BF16 (this one has neither); "
                         "use precision fp32 or auto")
    return resolved


def model_key(model: YOLOPose, image_hw: tuple[int, int], openvino_version: str | None = None) -> str:
    """Hex SHA-256 of the weights, config, input size and OpenVINO version: the IR cache's key.

    ``openvino_version`` None is the installed one (an int8 IR's provenance passes the one it
    was made with).
    """
    if openvino_version is None:
        import openvino as ov

        openvino_version = ov.__version__
    digest = hashlib.sha256()
    digest.update(json.dumps({"config": model.config.to_dict(), "classes": list(model.class_names or ()),
                              "image_hw": list(image_hw), "openvino": openvino_version}, sort_keys=True).encode())
    for name, tensor in model.state_dict().items():
        digest.update(name.encode())
        digest.update(tensor.detach().to("cpu", torch.float32).contiguous().numpy().tobytes())
    return digest.hexdigest()


def cached_ir(model: YOLOPose, image_hw: tuple[int, int], cache_dir: Path | None = None) -> Path:
    """Path of the OpenVINO IR (``.xml`` + ``.bin``; float32 input (B, 3, H, W) at ``image_hw``, dynamic
    batch) of ``model``, converted on a miss (~6 s for the ``cpu`` preset; a hit ~0.1 s).

    The files are written under a temporary name and renamed, so processes that build the same
    model at once (evaluation workers) never read a half-written file.
    """
    import openvino as ov

    from yolopose.engine.export import export_onnx

    folder = Path(cache_dir) if cache_dir is not None else user_cache() / "openvino"
    xml = folder / f"{model_key(model, image_hw)}.xml"
    if xml.is_file() and xml.with_suffix(".bin").is_file():
        return xml
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        onnx = export_onnx(model, Path(tmp) / "model.onnx", image_hw=image_hw)
        staged = Path(tmp) / "model.xml"
        ov.save_model(ov.convert_model(onnx), staged, compress_to_fp16=False)
        os.replace(staged.with_suffix(".bin"), xml.with_suffix(".bin"))  # .bin first: the .xml marks it complete
        os.replace(staged, xml)
    return xml


class OpenVINOYOLOPose:
    """A YOLOPose network compiled by OpenVINO for the CPU; a drop-in for the model in :func:`predict`.

    Args:
        model: the torch network (its weights, config and class names are taken; it is not kept).
        precision: ``auto`` (bf16 where native), ``bf16``, ``fp32`` or ``int8`` (the quantised IR
            beside ``checkpoint``; its float layers in bf16 where native, else fp32).
        num_threads: inference threads (None: ``torch.get_num_threads()``).
        cache_dir: IR cache folder (default ``<user cache>/yolopose/openvino``).
        checkpoint: the checkpoint ``model`` was loaded from (any form of
            :func:`~yolopose.checkpoint_format.resolve_checkpoint`); needed by ``int8`` only.

    Calling it maps a (B, H, W, 3) uint8 RGB batch at the network's input size
    (``config.image_size``, :func:`yolopose.imaging.resize_batch`) to the dict of the
    five final outputs (float32 tensors), as the torch model gives in eval mode for the
    normalised batch: the ImageNet normalisation and the layout change run inside the graph
    (OpenVINO's PrePostProcessor). Each batch size gets its own static-shape compile (static
    shapes run ~15 % faster than one dynamic-batch graph; measured), batch 1 at construction.
    """

    runtime = "openvino"

    def __init__(self, model: YOLOPose, precision: str = "auto", num_threads: int | None = None,
                 cache_dir: str | os.PathLike | None = None, checkpoint: str | os.PathLike | None = None) -> None:
        if num_threads is not None and num_threads < 1:
            raise ValueError(f"num_threads must be >= 1, got {num_threads}")
        self.precision = _resolve(precision)
        #: precision of the float layers: the whole graph's, or those NNCF left in float for int8
        self.float_precision = ("bf16" if cpu_has_bf16() else "fp32") if self.precision == INT8 else self.precision
        self.config, self.class_names = model.config, model.class_names
        self.image_hw = tuple(model.config.image_size)
        self.num_threads = int(num_threads or torch.get_num_threads())
        if self.precision == INT8:
            from yolopose.engine.int8 import find_int8_ir

            if checkpoint is None:
                raise ValueError("precision int8 reads the int8 IR beside the checkpoint: pass the checkpoint the "
                                 "model was loaded from (checkpoint=...)")
            self.ir = find_int8_ir(checkpoint, lambda version: model_key(model, self.image_hw, version), self.image_hw)
        else:
            self.ir = cached_ir(model, self.image_hw, None if cache_dir is None else Path(cache_dir))
        self._requests: dict[int, tuple] = {}
        self._request(1)

    def _request(self, batch: int):
        """(infer request, output ports) of the graph compiled for ``batch`` images (compiled on first use)."""
        if batch not in self._requests:
            import openvino as ov
            from openvino.preprocess import PrePostProcessor

            core = ov.Core()
            graph = core.read_model(str(self.ir))
            graph.reshape([batch, 3, *self.image_hw])
            ppp = PrePostProcessor(graph)
            ppp.input().tensor().set_element_type(ov.Type.u8).set_layout(ov.Layout("NHWC"))
            ppp.input().model().set_layout(ov.Layout("NCHW"))
            ppp.input().preprocess().convert_element_type(ov.Type.f32).mean(
                (255.0 * IMAGENET_MEAN).tolist()).scale((255.0 * IMAGENET_STD).tolist())
            compiled = core.compile_model(ppp.build(), "CPU", {
                "INFERENCE_PRECISION_HINT": _OV_PRECISION[self.float_precision],
                "INFERENCE_NUM_THREADS": self.num_threads,
                "PERFORMANCE_HINT": "LATENCY",
                "ENABLE_CPU_PINNING": False,
            })
            request = compiled.create_infer_request()
            request.infer({0: np.zeros((batch, *self.image_hw, 3), np.uint8)})  # the first inference sets up: not on a frame
            self._requests[batch] = (request, [compiled.output(k) for k in OUTPUT_KEYS])
        return self._requests[batch]

    def __call__(self, batch: np.ndarray) -> dict[str, torch.Tensor]:
        if (not isinstance(batch, np.ndarray) or batch.dtype != np.uint8 or batch.ndim != 4
                or tuple(batch.shape[1:]) != (*self.image_hw, 3)):
            got = f"{batch.dtype} {batch.shape}" if isinstance(batch, np.ndarray) else type(batch).__name__
            raise ValueError(f"batch must be a uint8 (B, {self.image_hw[0]}, {self.image_hw[1]}, 3) RGB array "
                             f"(yolopose.imaging.resize_batch), got {got}")
        request, outputs = self._request(batch.shape[0])
        result = request.infer({0: np.ascontiguousarray(batch)})
        return {k: torch.from_numpy(np.array(result[o])) for k, o in zip(OUTPUT_KEYS, outputs)}

    def predict(self, images, K, score_threshold: float = DEFAULT_SCORE_THRESHOLD):
        """Detections with 6D poses, as :meth:`yolopose.models.model.YOLOPose.predict`."""
        return predict(self, images, K, score_threshold=score_threshold)
