"""Shared test setup: the YCB models come from ../shared/ycb (never copied into the repo)."""

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_YCB = Path(os.environ.get("YCB_GRASP_TEST_MODELS", REPO.parent / "shared" / "ycb"))

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ["YCB_GRASP_MODELS"] = str(SHARED_YCB)


@pytest.fixture(scope="session")
def ycb_root() -> Path:
    if not (SHARED_YCB / "manifest.json").is_file():
        pytest.fail(f"shared YCB models not found at {SHARED_YCB}; set YCB_GRASP_TEST_MODELS")
    return SHARED_YCB
