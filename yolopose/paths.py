"""Where yolopose keeps files of its own (``<user cache>/yolopose``, platformdirs), and checks of
output paths given on a command line (shared with the ``ycb-grasp`` CLI; no torch import)."""

from __future__ import annotations

import os
from pathlib import Path


def user_cache() -> Path:
    """``platformdirs.user_cache_dir("yolopose")``: converted backbones, feature caches."""
    from platformdirs import user_cache_dir

    return Path(user_cache_dir("yolopose"))


def check_output_folder(path: str | os.PathLike, flag: str = "--out") -> Path:
    """``path`` if it is, or can become, a folder this process writes into; else a ValueError naming ``flag``."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{flag} {path}: a file is there, not a folder; give a folder path")
    existing = next(p for p in (path, *path.parents) if p.exists())
    if not existing.is_dir():
        raise ValueError(f"{flag} {path}: {existing} is a file, so no folder can be made below it")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ValueError(f"{flag} {path}: no permission to write in {existing}")
    return path
