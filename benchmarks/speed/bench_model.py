"""YOLOPose forward latency and FLOPs per camera frame on this CPU: eager PyTorch, onnxruntime, OpenVINO.

For each preset it times batch-1 inference of

* the 640x480 camera frame resized to the preset's input size (the deployed path; for
  ``paper`` this is 640x480 itself), network only and end to end with ``predict()``
  (resize, normalise, network, decoding);
* the raw 640x480 frame fed to the network without resizing (``small`` only, for comparison).

OpenVINO (:class:`yolopose.engine.openvino_runtime.OpenVINOYOLOPose`, the estimator's default
runtime on the CPU) runs at the preset's input size only; its network time includes the
ImageNet normalisation, which runs inside its graph. Two measures per runtime:

* wall time with ``--threads`` threads (median and min of ``--repeats`` after 3 warm-up runs);
  other jobs on the machine inflate it, badly so for PyTorch's spinning OpenMP threads;
* CPU time of the process with ONE thread (``time.process_time``), which other jobs
  barely affect: the compute cost itself. Two idle cores give about this / 1.7-1.9.

It also measures the machine's fp32 matmul throughput (square 1024 and 2048 matmuls) in the same
run and counts FLOPs with ``torch.utils.flop_counter.FlopCounterMode``. Prints a Markdown table
and writes it to ``benchmarks/results/model_latency.md``.

    python benchmarks/speed/bench_model.py            # 2 threads, 20 repeats
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort
import openvino
import torch
from torch.utils.flop_counter import FlopCounterMode
from tqdm import tqdm

from yolopose import YOLOPose, get_config
from yolopose.engine.export import OnnxYOLOPose, export_onnx
from yolopose.engine.openvino_runtime import OpenVINOYOLOPose
from yolopose.models.inference import predict, resize_batch
from yolopose.precision import autocast

from machine import cpu_name  # benchmarks/speed/machine.py

CAMERA_HW = (480, 640)
K_CAMERA = np.array([[1066.8, 0.0, 312.99], [0.0, 1067.5, 241.31], [0.0, 0.0, 1.0]])
RESULTS = Path(__file__).resolve().parents[1] / "results" / "model_latency.md"


def time_ms(fn, repeats: int, clock=time.perf_counter, warmup: int = 3) -> tuple[float, float]:
    """(median, min) of ``clock`` time spent in ``fn()``, in ms, over ``repeats`` runs after ``warmup`` runs."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = clock()
        fn()
        times.append(clock() - start)
    return 1000.0 * statistics.median(times), 1000.0 * min(times)


def matmul_gflops(n: int, repeats: int = 10) -> float:
    a, b = torch.randn(n, n), torch.randn(n, n)
    return 2 * n**3 / (time_ms(lambda: a @ b, repeats)[0] / 1000.0) / 1e9


def count_gflops(model: YOLOPose, x: torch.Tensor) -> float:
    counter = FlopCounterMode(display=False)
    with counter:  # FlopCounterMode's module tracker fails under no_grad
        model(x)
    return counter.get_total_flops() / 1e9


def bench_case(model: YOLOPose, hw: tuple[int, int], repeats: int, threads: int, onnx_path: Path, end_to_end: bool) -> dict:
    x = torch.randn(1, 3, *hw)
    export_onnx(model, onnx_path, image_hw=hw)
    row = {"input": f"{hw[1]}x{hw[0]}", "gflops": count_gflops(model, x), "predict": None}
    session = OnnxYOLOPose(onnx_path, num_threads=threads)
    with torch.no_grad():
        row["eager"] = time_ms(lambda: model(x), repeats)
        with autocast("bf16", "cpu"):
            row["eager_bf16"] = time_ms(lambda: model(x), repeats)
        row["onnx"] = time_ms(lambda: session(x.numpy()), repeats)
        if end_to_end:
            frame = np.random.default_rng(0).integers(0, 256, (*CAMERA_HW, 3), dtype=np.uint8)
            row["predict"] = time_ms(lambda: model.predict(frame, K_CAMERA, precision="fp32"), repeats)
            row["predict_bf16"] = time_ms(lambda: model.predict(frame, K_CAMERA, precision="bf16"), repeats)
            batch = resize_batch([frame], hw)
            with tempfile.TemporaryDirectory() as cache:  # one IR for both precisions (it is precision-free)
                for precision in ("fp32", "bf16"):
                    net = OpenVINOYOLOPose(model, precision=precision, num_threads=threads, cache_dir=cache)
                    row[f"openvino_{precision}"] = time_ms(lambda: net(batch), repeats)
                    row[f"predict_openvino_{precision}"] = time_ms(lambda: predict(net, frame, K_CAMERA), repeats)
        torch.set_num_threads(1)
        session1 = OnnxYOLOPose(onnx_path, num_threads=1)
        row["eager_cpu1"] = time_ms(lambda: model(x), repeats, clock=time.process_time)[0]
        row["onnx_cpu1"] = time_ms(lambda: session1(x.numpy()), repeats, clock=time.process_time)[0]
        torch.set_num_threads(threads)
    return row


def markdown(rows: list[dict], args, gflops_mm: dict, loads: tuple[float, float]) -> str:
    def fmt(t: tuple[float, float] | None) -> str:
        return "-" if t is None else f"{t[0]:.0f} ({t[1]:.0f})"

    lines = [
        f"Machine: {cpu_name()}, 2-core CPU, no GPU; torch {torch.__version__}, onnxruntime {ort.__version__}, "
        f"OpenVINO {openvino.__version__}; batch 1.",
        f"fp32 matmul in the same run ({args.threads} threads): 1024^3 {gflops_mm[1024]:.0f} GFLOP/s, 2048^3 {gflops_mm[2048]:.0f} GFLOP/s.",
        f"1-min load average before / after: {loads[0]:.1f} / {loads[1]:.1f} (other jobs share the cores and inflate wall times).",
        "",
        f"Wall: median (min) ms of {args.repeats} runs with {args.threads} threads (torch.set_num_threads, onnxruntime intra-op).",
        "CPU 1 thr: median CPU time (ms) of the process running with one thread; robust to other jobs.",
        "",
        "eager bf16: under bfloat16 autocast (channels-last backbone, AMX); OpenVINO: bf16 = every layer in bf16 "
        "(AMX), normalisation inside the graph; predict(): resize, normalise, network, decoding of a 640x480 uint8 "
        "frame, the estimator's work per frame.",
        "",
        "| preset | case | net input (WxH) | GFLOPs | eager fp32 wall | eager bf16 wall | eager fp32 CPU 1 thr "
        "| onnxruntime wall | onnxruntime CPU 1 thr | OpenVINO fp32 wall | OpenVINO bf16 wall "
        "| predict() eager fp32 | predict() eager bf16 | predict() OpenVINO fp32 | predict() OpenVINO bf16 |",
        "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in rows:
        lines.append(
            f"| {r['preset']} | {r['what']} | {r['input']} | {r['gflops']:.1f} | {fmt(r['eager'])} | {fmt(r['eager_bf16'])} "
            f"| {r['eager_cpu1']:.0f} | {fmt(r['onnx'])} | {r['onnx_cpu1']:.0f} | {fmt(r.get('openvino_fp32'))} "
            f"| {fmt(r.get('openvino_bf16'))} | {fmt(r['predict'])} | {fmt(r.get('predict_bf16'))} "
            f"| {fmt(r.get('predict_openvino_fp32'))} | {fmt(r.get('predict_openvino_bf16'))} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--presets", nargs="+", default=["cpu", "small", "paper"])
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    load_before = os.getloadavg()[0]
    gflops_mm = {n: matmul_gflops(n) for n in (1024, 2048)}
    cases = []
    for preset in args.presets:
        hw = tuple(get_config(preset).image_size)
        cases.append((preset, hw, "640x480 frame resized to the preset input", True))
        if hw != CAMERA_HW:
            cases.append((preset, CAMERA_HW, "raw 640x480 frame, not resized", False))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, (preset, hw, what, e2e) in enumerate(tqdm(cases, desc="benchmark")):
            model = YOLOPose(get_config(preset)).eval()
            rows.append({"preset": preset, "what": what, **bench_case(model, hw, args.repeats, args.threads, Path(tmp) / f"{i}.onnx", e2e)})
    table = markdown(rows, args, gflops_mm, (load_before, os.getloadavg()[0]))
    print(table)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(table + f"\n\nCommand: `python benchmarks/speed/bench_model.py {' '.join(sys.argv[1:])}`\n")


if __name__ == "__main__":
    main()
