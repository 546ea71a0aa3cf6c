"""The network's training cost of ``train_c5_stages`` on cached maps, against the frozen backbone.

Forward and backward of the ``cpu`` preset (fresh weights, training mode, bf16 autocast) on one
random cached batch: the stride-16 and stride-32 maps for the frozen backbone, the stride-16 map
alone with ``train_c5_stages`` (the stages after it run in the step). The loss and the Hungarian
matcher are left out (the same for both), so the ratio bounds a real step's from above. Rounds
alternate the two; the first is untimed.

    python benchmarks/speed/bench_c5_stages.py --batch 8 --rounds 6 --threads 1
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from yolopose import YOLOPose, get_config


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--rounds", type=int, default=6)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    models = {}
    for flag in (False, True):
        cfg = get_config("cpu")
        cfg.train_c5_stages = flag
        models[flag] = YOLOPose(cfg).train()
    h, w = (s // 16 for s in models[False].config.image_size)
    c4 = torch.randn(args.batch, models[False].backbone.channels[0], h, w).to(torch.bfloat16)
    with torch.no_grad():
        c5 = models[False].backbone.c5_from_c4(c4.float()).to(torch.bfloat16)
    maps = {False: [c4, c5], True: [c4]}
    times: dict[bool, list[float]] = {False: [], True: []}
    for r in range(args.rounds):
        for flag, model in models.items():
            tic = time.perf_counter()
            with torch.autocast("cpu", torch.bfloat16):
                out = model([m.clone() for m in maps[flag]])
                loss = sum(v.float().sum() for k, v in out.items() if k.startswith("pred_"))
            loss.backward()
            model.zero_grad(set_to_none=True)
            if r:
                times[flag].append(time.perf_counter() - tic)
    frozen, c5_trained = (statistics.median(times[f]) * 1000 for f in (False, True))
    print(f"cpu preset, batch {args.batch}, {args.threads} thread(s), {args.rounds - 1} timed rounds: frozen backbone "
          f"{frozen:.0f} ms, train_c5_stages {c5_trained:.0f} ms ({c5_trained / frozen:.2f}x), forward + backward")


if __name__ == "__main__":
    main()
