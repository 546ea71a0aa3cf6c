"""Where the shipped network's OpenVINO CPU time goes: per-layer times grouped by network part.

Compiles the checkpoint's cached OpenVINO IR (:func:`yolopose.engine.openvino_runtime.cached_ir`)
with OpenVINO's per-layer profiling (``PERF_COUNT``), runs ``--repeats`` batch-1 inferences of a
random input after 5 warm-up runs, and sums each layer's real time into the part of the network its
ONNX node name comes from: the backbone (EfficientNet-Lite stem, blocks, head conv), the encoder
(input projections and the hybrid encoder), the decoder (with query selection), the prediction
heads, RotEst, and the rest. With one thread the split is the compute cost, which other jobs on
the machine barely change; the wall time is printed beside it.

    python benchmarks/speed/profile_openvino.py --threads 1 --precision bf16 --repeats 20 \\
        --out benchmarks/results/model_latency_parts.md
"""

from __future__ import annotations

import argparse
import collections
import os
import time
from pathlib import Path

import numpy as np
import openvino as ov

from machine import cpu_name, write_report
from yolopose.engine.checkpoint import load
from yolopose.engine.openvino_runtime import cached_ir

PARTS = (("backbone", ("blocks", "conv_stem", "conv_head", "bn0", "bn1")), ("encoder", ("encoder", "input_proj")),
         ("decoder", ("decoder", "query", "enc_")), ("heads", ("heads",)), ("rotest", ("rotest",)))


def part_of(node_name: str) -> str:
    """The network part of an ONNX node name such as ``/model/blocks.3/...`` (``rest`` if none)."""
    pieces = node_name.strip("/").split("/")
    module = pieces[1] if len(pieces) > 1 and pieces[0] == "model" else ""
    return next((part for part, prefixes in PARTS if module.startswith(prefixes)), "rest")


def main() -> None:
    from ycb_grasp.estimators.learned import DEFAULT_CHECKPOINT

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--checkpoint", default=str(DEFAULT_CHECKPOINT))
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--precision", choices=("bf16", "f32"), default="bf16")
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "results" / "model_latency_parts.md")
    args = parser.parse_args()
    model = load(args.checkpoint).model.eval()
    H, W = model.config.image_size
    compiled = ov.Core().compile_model(ov.Core().read_model(cached_ir(model, (H, W))), "CPU", {
        "INFERENCE_PRECISION_HINT": args.precision, "INFERENCE_NUM_THREADS": str(args.threads),
        "PERF_COUNT": "YES", "PERFORMANCE_HINT": "LATENCY"})
    request = compiled.create_infer_request()
    x = np.random.default_rng(0).random((1, 3, H, W), dtype=np.float32)
    for _ in range(5):
        request.infer({0: x})
    ms, walls = collections.Counter(), []
    load_before = os.getloadavg()[0]
    for _ in range(args.repeats):
        tic = time.perf_counter()
        request.infer({0: x})
        walls.append((time.perf_counter() - tic) * 1e3)
        for layer in request.profiling_info:
            ms[part_of(layer.node_name)] += layer.real_time.total_seconds() * 1e3 / args.repeats
    total = sum(ms.values())
    lines = [f"OpenVINO {ov.__version__} {args.precision}, {args.threads} thread(s), batch 1, network input {W}x{H}, "
             f"`{Path(args.checkpoint).name}`; {cpu_name()}, {os.cpu_count()} CPUs; 1-min load average "
             f"{load_before:.1f} before, {os.getloadavg()[0]:.1f} after.", "",
             "| part | ms per inference (sum of layer times) | share |", "|---|---:|---:|"]
    lines += [f"| {part} | {ms[part]:.2f} | {100 * ms[part] / total:.0f} % |"
              for part in [p for p, _ in PARTS] + ["rest"]]
    lines += [f"| all | {total:.2f} | 100 % |", "",
              f"Wall time per inference: median {sorted(walls)[len(walls) // 2]:.1f} ms over {args.repeats}.", "",
              f"Command: `python benchmarks/speed/profile_openvino.py --threads {args.threads} --precision "
              f"{args.precision} --repeats {args.repeats}`"]
    write_report(args.out, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
