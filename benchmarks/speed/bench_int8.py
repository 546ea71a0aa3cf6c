"""int8 against the float OpenVINO graph: latency per frame, interleaved in one run, and the AUCs of ``yolopose eval``.

Builds the OpenVINO runtime of ``--checkpoint`` in its float precision (``--float-precision``,
default ``auto``: bf16 where the CPU has it), in ``int8`` (the IR ``yolopose quantize`` wrote
beside it) and, per ``--variants LABEL=CKPT``, in int8 from other copies of the same checkpoint
whose IRs were quantised with other ``yolopose quantize`` flags. On the first ``--frames`` images
of a BOP split (640x480) it times each frame on every graph in turn (the order rotated from frame
to frame), for ``--repeats`` passes after one untimed pass:

* network: the runtime called on the resized uint8 batch (1, H, W, 3) (normalisation inside the
  graph, the five outputs back as tensors);
* ``predict()``: resize, network and decoding of one frame, end to end.

Every graph sees the same frames at nearly the same moment, so their ratios hold under a load
that changes during the run; the report states the load average before and after and the
niceness. ``--reports LABEL=DIR`` adds the class-mean AUCs of ``yolopose eval`` report folders
(``results.json``), one table per split, the first report of a split its baseline, with the
quantisation flags of each int8 report's IR read from its provenance. Writes
``benchmarks/results/int8_quantization.md``.

    nice -n 19 python benchmarks/speed/bench_int8.py --checkpoint CKPT --data DATA --split test \\
        --reports "OpenVINO bf16=EVAL/test_bf16" "OpenVINO int8=EVAL/test_int8"
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from machine import cpu_name, write_report  # benchmarks/speed/machine.py

RESULTS = Path(__file__).resolve().parents[1] / "results" / "int8_quantization.md"
MAIN = "IBB + RotEst for R and head for t"  # the network's own pose (yolopose eval's Table 1 row)
METRICS = (("auc_add_s", "AUC ADD-S"), ("auc_add_or_s", "AUC ADD(-S)"), ("add_or_s_01d", "ADD(-S) 0.1d"))


def time_interleaved(nets: dict, frames: list[np.ndarray], Ks: list[np.ndarray], repeats: int) -> dict:
    """ms per frame of every runtime: {label: {"network": [...], "predict": [...]}}, frames interleaved."""
    from yolopose.imaging import resize_batch
    from yolopose.models.inference import predict

    labels = list(nets)
    times = {label: {"network": [], "predict": []} for label in labels}
    for timed in (False, *([True] * repeats)):
        for i, (frame, K) in enumerate(zip(frames, Ks)):
            for label in labels[i % len(labels):] + labels[:i % len(labels)]:
                net = nets[label]
                batch = resize_batch([frame], net.image_hw)
                tic = time.perf_counter()
                net(batch)
                mid = time.perf_counter()
                predict(net, frame, K, score_threshold=0.0)
                end = time.perf_counter()
                if timed:
                    times[label]["network"].append(1000.0 * (mid - tic))
                    times[label]["predict"].append(1000.0 * (end - mid))
    return times


def summary(ms: list[float]) -> str:
    ordered = sorted(ms)
    return f"{statistics.median(ms):.1f} | {statistics.fmean(ms):.1f} | {ordered[int(0.9 * (len(ms) - 1))]:.1f}"


def latency_table(times: dict) -> list[str]:
    base = next(iter(times))
    lines = ["| graph | stage | median ms | mean ms | p90 ms | median / first row's |", "|---|---|---:|---:|---:|---:|"]
    for stage, name in (("network", "network"), ("predict", "`predict()` end to end")):
        for label, t in times.items():
            ratio = statistics.median(t[stage]) / statistics.median(times[base][stage])
            lines.append(f"| {label} | {name} | {summary(t[stage])} | {ratio:.2f} |")
    return lines


def quantize_flags(checkpoint: str | Path) -> str:
    """The ``yolopose quantize`` flags of the int8 IR beside ``checkpoint``, from its provenance."""
    from yolopose.engine.int8 import files_beside

    record = json.loads(files_beside(checkpoint).json.read_text())
    flags = [f"--split {record['split']}", f"--images {record['images']}"]
    if record["float_modules"]:
        flags.append("--float " + " ".join(record["float_modules"]))
    if not record.get("float_depthwise", False):  # provenance written before the option: depthwise in int8
        flags.append("--int8-depthwise")
    api = "" if record.get("fast_bias_correction", True) else " + fast_bias_correction=False (API)"
    return "`" + " ".join(flags) + "`" + api


def accuracy_tables(reports: list[tuple[str, Path]]) -> list[str]:
    """One table per split of the reports (in order of appearance), differences to its first report."""
    rows = [(label, json.loads((folder / "results.json").read_text())) for label, folder in reports]
    lines: list[str] = []
    for split in dict.fromkeys(report["split"] for _, report in rows):
        of_split = [(label, report) for label, report in rows if report["split"] == split]
        first = of_split[0][1]
        base = first["table3"][MAIN]
        lines += [f"### Split `{split}`: {first['images']} images, {first['instances']} object instances", "",
                  "| graph | quantised with | " + " | ".join(h for _, h in METRICS) + " | difference to the first row |",
                  "|---|---|" + "---:|" * (len(METRICS) + 1)]
        for label, report in of_split:
            m = report["table3"][MAIN]
            flags = quantize_flags(report["checkpoint"]) if report["precision"] == "int8" else "-"
            diff = ", ".join(f"{m[k] - base[k]:+.2f}" for k, _ in METRICS)
            lines.append(f"| {label} | {flags} | " + " | ".join(f"{m[k]:.2f}" for k, _ in METRICS) + f" | {diff} |")
        lines.append("")
    lines += ["Class means of the network's pose (IBB + RotEst for R, head for t), each row one report of "
              "`yolopose eval --data DATA --split S --checkpoint C --runtime openvino --precision P --out EVAL/NAME` "
              "(P: auto, fp32, or int8 with C's int8 IR written by `yolopose quantize --checkpoint C --data DATA` "
              "with the flags shown)."]
    return lines


def cpu_features() -> str:
    """Which of the CPU's int8 / bf16 instruction sets ``/proc/cpuinfo`` lists (AVX-512 VNNI, AVX-512 BF16, AMX)."""
    try:
        flags = set(next(line for line in Path("/proc/cpuinfo").read_text().splitlines()
                         if line.startswith("flags")).split(":", 1)[1].split())
    except (OSError, StopIteration):
        return "CPU flags unknown"
    names = {"avx512_vnni": "AVX-512 VNNI", "avx512_bf16": "AVX-512 BF16", "amx_int8": "AMX int8", "amx_bf16": "AMX bf16"}
    return ", ".join(f"{label} {'yes' if flag in flags else 'no'}" for flag, label in names.items())


def pairs(items: list[str]) -> list[tuple[str, Path]]:
    """``LABEL=PATH`` arguments -> (label, path)."""
    out = []
    for item in items:
        label, sep, path = item.partition("=")
        if not sep:
            raise SystemExit(f"expected LABEL=PATH, got {item!r}")
        out.append((label, Path(path)))
    return out


def command(args: argparse.Namespace) -> str:
    """The command line of this run with the machine's paths as placeholders (CKPT, DATA, EVAL/<folder>/<name>)."""
    parts = ["nice", "-n", str(os.nice(0)), "python", "benchmarks/speed/bench_int8.py", "--checkpoint", "CKPT",
             "--data", "DATA", "--split", args.split, "--frames", str(args.frames), "--repeats", str(args.repeats),
             "--float-precision", args.float_precision, "--threads", str(args.threads)]
    if args.variants:
        parts += ["--variants", *(f'"{label}=CKPT_{i}"' for i, (label, _) in enumerate(pairs(args.variants), 1))]
    if args.reports:
        parts += ["--reports", *(f'"{label}=EVAL/{folder.parent.name}/{folder.name}"'
                                 for label, folder in pairs(args.reports))]
    if args.load_note:
        parts += ["--load-note", f'"{args.load_note}"']
    return " ".join(parts)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", type=Path, required=True, help="checkpoint with its int8 IR beside it")
    p.add_argument("--data", type=Path, required=True, help="BOP dataset folder")
    p.add_argument("--split", default="test")
    p.add_argument("--frames", type=int, default=40)
    p.add_argument("--repeats", type=int, default=3, help="timed passes over the frames (after one untimed)")
    p.add_argument("--float-precision", default="auto", choices=["auto", "fp32", "bf16"], help="the baseline graph")
    p.add_argument("--variants", nargs="*", default=[], metavar="LABEL=CKPT",
                   help="more int8 graphs: copies of --checkpoint with IRs of other quantize flags beside them")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--reports", nargs="*", default=[], metavar="LABEL=DIR", help="yolopose eval report folders")
    p.add_argument("--load-note", default="", help="what else ran on the machine, for the report")
    p.add_argument("--out", type=Path, default=RESULTS)
    args = p.parse_args()

    from yolopose.data.bop import BopDataset
    from yolopose.engine.checkpoint import load
    from yolopose.engine.openvino_runtime import OpenVINOYOLOPose

    load_before = os.getloadavg()
    samples = list(BopDataset(args.data, args.split))[: args.frames]
    frames, Ks = [s.load_image() for s in samples], [s.K for s in samples]
    model = load(args.checkpoint).model
    base = OpenVINOYOLOPose(model, precision=args.float_precision, num_threads=args.threads)
    nets = {f"OpenVINO {base.precision}": base}
    for label, ckpt in [("int8", args.checkpoint), *pairs(args.variants)]:
        net = OpenVINOYOLOPose(model, precision="int8", num_threads=args.threads, checkpoint=ckpt)
        nets[f"OpenVINO {label} ({quantize_flags(ckpt)}; float layers {net.float_precision})"] = net
    times = time_interleaved(nets, frames, Ks, args.repeats)
    load_after = os.getloadavg()

    size = f"{frames[0].shape[1]}x{frames[0].shape[0]}"
    lines = ["# int8 post-training quantisation of YOLOPose (OpenVINO, NNCF)", "", "## Latency per frame", ""]
    lines += latency_table(times)
    lines += ["", f"{len(frames)} frames {size} of split `{args.split}`, {args.repeats} timed passes after one untimed, "
                  f"every frame on each graph in turn (order rotated per frame), batch 1, {args.threads} OpenVINO "
                  f"threads, network input {model.config.image_size[1]}x{model.config.image_size[0]}; "
                  f"{cpu_name()} ({cpu_features()}), {os.cpu_count()} CPUs, torch {torch.__version__}, "
                  f"niceness {os.nice(0)}, "
                  f"OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', 'unset')}; 1-min load average "
                  f"{load_before[0]:.1f} before, {load_after[0]:.1f} after"
                  + (f" ({args.load_note})" if args.load_note else "") + "."]
    if args.reports:
        lines += ["", "## Accuracy", ""] + accuracy_tables(pairs(args.reports))
    from yolopose.engine.int8 import files_beside

    record = json.loads(files_beside(args.checkpoint).json.read_text())
    keep = ("checkpoint", "weights_sha256", "split", "images", "model_type", "float_modules", "float_depthwise",
            "nncf", "openvino")
    lines += ["", "## The int8 IR", "", "Provenance of the `int8` graph (`.int8.json`): "
              + ", ".join(f"{k} `{record.get(k)}`" for k in keep) + "."]
    lines += ["", f"Command: `{command(args)}` (CKPT: the checkpoint with its int8 IR beside it, CKPT_i: copies of it "
                  "with the variants' IRs, DATA: the rendered dataset, EVAL: the `yolopose eval` report folders)"]
    write_report(args.out, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
