"""Static checks over every Python file of the repository (package, env, benchmarks, examples, tests).

A name that is used but never bound (a dropped import, a renamed helper) only fails when its line
runs, and most benchmark scripts run outside the suite; ruff's pyflakes rules find them from the
source: F821 undefined name, F811 redefinition of an unused name, F823 local used before assignment.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RULES = "F821,F811,F823"


def test_no_undefined_or_shadowed_names():
    folders = [str(REPO / f) for f in ("yolopose", "envs", "benchmarks", "examples", "tests", "assets")]
    run = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", "--isolated", "--select", RULES,
                          "--output-format", "concise", *folders], capture_output=True, text=True)
    assert run.returncode == 0, f"ruff {RULES}:\n{run.stdout}{run.stderr}"
