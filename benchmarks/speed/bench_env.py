"""Speed of YCBGrasp-v0 against bare MuJoCo on the same model; writes ``benchmarks/results/env_speed.md``.

Runs ``ycb-grasp bench`` (the measuring code is :mod:`ycb_grasp.tools.bench`) with ``--out`` set to
the results file; every other argument is passed through (a later ``--out`` wins):

    MUJOCO_GL=egl python benchmarks/speed/bench_env.py                 # 5 objects, 640x480, 10 episodes x 20 steps
    MUJOCO_GL=egl python benchmarks/speed/bench_env.py --episodes 20 --frames 60
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

RESULTS = Path(__file__).resolve().parents[1] / "results" / "env_speed.md"


def main() -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from ycb_grasp.cli import main as cli_main

    return cli_main(["bench", "--out", str(RESULTS), *sys.argv[1:]])


if __name__ == "__main__":
    sys.exit(main())
