"""Render a recipe's splits with ``ycb-grasp render-dataset`` (the simulator lives in the env package).

``yolopose`` imports no simulator: the recipe runs the env package's command in subprocesses,
``shards`` at a time for one split (``--shard I/N``: disjoint scene folders, one dataset). The
command resumes a split it left unfinished, so a rerun recipe renders only what is missing.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

from yolopose.recipe.config import RecipeConfig
from yolopose.recipe.protocol import SplitSpec


class RenderError(RuntimeError):
    """``ycb-grasp render-dataset`` is missing or failed (the message says which and why)."""


def render_command(root: Path, spec: SplitSpec, images: int, recipe: RecipeConfig, shard: tuple[int, int],
                   images_per_scene: int = 1) -> list[str]:
    """The ``ycb-grasp render-dataset`` argument list of one shard of split ``spec``."""
    cmd = [sys.executable, "-m", "ycb_grasp.cli", "render-dataset", "--out", str(root), "--split", spec.name,
           "--images", str(images), "--seed", str(spec.seed), "--format", recipe.image_format,
           "--images-per-scene", str(images_per_scene), "--shard", f"{shard[0]}/{shard[1]}", "--no-progress"]
    if spec.randomize:
        cmd += ["--randomize", spec.randomize]
    if spec.scenario != "pick":
        cmd += ["--scenario", spec.scenario]
    if spec.camera != "scene":
        cmd += ["--camera", spec.camera]
    if recipe.objects:
        cmd += ["--objects", *recipe.objects]
    return cmd


def render_split(root: Path, spec: SplitSpec, images: int, recipe: RecipeConfig, images_per_scene: int = 1,
                 log: Path | None = None) -> None:
    """Render ``images`` images of split ``spec`` into the BOP root ``root``, in ``recipe.shards`` processes.

    Their output goes to ``log`` (appended); a failed shard raises a RenderError with its last lines.
    """
    if importlib.util.find_spec("ycb_grasp") is None:
        raise RenderError("yolopose recipe renders its data with the env package's `ycb-grasp render-dataset`; "
                           "install it (pip install -e . in the repository) or give --out a folder that holds the data")
    shards = max(1, min(recipe.shards, -(-images // images_per_scene)))
    log = log or root / "render.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    with log.open("a") as out:
        procs = [subprocess.Popen(render_command(root, spec, images, recipe, (i, shards), images_per_scene),
                                  stdout=out, stderr=subprocess.STDOUT, env=env) for i in range(shards)]
        codes = [p.wait() for p in procs]
    if any(codes):
        tail = "".join(log.read_text().splitlines(keepends=True)[-15:])
        raise RenderError(f"ycb-grasp render-dataset failed for split {spec.name} (exit codes {codes}); "
                           f"the last lines of {log}:\n{tail}")
