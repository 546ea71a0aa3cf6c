"""Where yolopose keeps files of its own: ``<user cache>/yolopose`` (platformdirs)."""

from __future__ import annotations

from pathlib import Path


def user_cache() -> Path:
    """``platformdirs.user_cache_dir("yolopose")``: converted backbones, feature caches."""
    from platformdirs import user_cache_dir

    return Path(user_cache_dir("yolopose"))
