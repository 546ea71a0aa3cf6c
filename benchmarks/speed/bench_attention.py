"""Forward + backward of ``scaled_dot_product_attention`` in bfloat16 and float32 at the ``cpu``
preset's training shapes, per backend: why CPU training runs the attention core in float32
(:class:`yolopose.models.transformer.Attention`). Writes ``benchmarks/results/attention_precision.md``.

    python benchmarks/speed/bench_attention.py --repeats 10
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch
from torch.nn.attention import SDPBackend, sdpa_kernel

from machine import cpu_name, write_report

RESULTS = Path(__file__).resolve().parents[1] / "results" / "attention_precision.md"
#: (name, batch, heads, query tokens, key tokens, head dim) of the cpu preset at batch 32 (240 x 320 input)
SHAPES = (("encoder self-attention (stride-32 tokens)", 32, 8, 80, 80, 32),
          ("decoder self-attention (20 queries)", 32, 8, 20, 20, 32),
          ("decoder cross-attention (stride-16 memory)", 32, 8, 20, 300, 32))


def seconds(backend: SDPBackend, dtype: torch.dtype, shape: tuple[int, ...], repeats: int) -> tuple[float, float]:
    """Median (forward, forward + backward) seconds of one call."""
    B, H, Lq, Lk, D = shape
    q, k, v = (torch.randn(B, H, n, D, dtype=dtype, requires_grad=True) for n in (Lq, Lk, Lk))
    forward, total = [], []
    with sdpa_kernel(backend):
        for i in range(repeats + 2):
            tic = time.perf_counter()
            out = torch.nn.functional.scaled_dot_product_attention(q, k, v)
            mid = time.perf_counter()
            out.sum().backward()
            if i >= 2:  # two warm-up calls
                forward.append(mid - tic)
                total.append(time.perf_counter() - tic)
    return sorted(forward)[len(forward) // 2], sorted(total)[len(total) // 2]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    rows = ["| attention | shape (B, heads, Lq, Lk, d) | backend | bf16 fwd / fwd+bwd ms | fp32 fwd / fwd+bwd ms | fp32 / bf16 (fwd+bwd) |",
            "|---|---|---|---:|---:|---:|"]
    for name, *shape in SHAPES:
        for backend in (SDPBackend.FLASH_ATTENTION, SDPBackend.MATH):
            bf = seconds(backend, torch.bfloat16, tuple(shape), args.repeats)
            fp = seconds(backend, torch.float32, tuple(shape), args.repeats)
            rows.append(f"| {name} | {tuple(shape)} | {backend.name.lower()} | {bf[0] * 1e3:.1f} / {bf[1] * 1e3:.1f} "
                        f"| {fp[0] * 1e3:.1f} / {fp[1] * 1e3:.1f} | {fp[1] / bf[1]:.2f} |")
    rows += ["", f"Median of {args.repeats} calls after 2 warm-up, {args.threads} torch threads; {cpu_name()}, torch "
             f"{torch.__version__}.", f"Command: `python benchmarks/speed/bench_attention.py --repeats {args.repeats}`", ""]
    write_report(RESULTS, "\n".join(rows))


if __name__ == "__main__":
    main()
