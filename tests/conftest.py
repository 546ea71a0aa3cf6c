"""Shared test setup: the tests find the YCB models the way the library does.

Order: ``$YCB_GRASP_TEST_MODELS`` (tests only), then ``$YCB_GRASP_MODELS`` (the library's
variable), then ``../shared/ycb`` beside the repository (the project's machines and CI), then the
download location of ``ycb-grasp download-assets``. The models are never copied into the repo.
"""

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
os.environ.setdefault("MUJOCO_GL", "egl")


def _complete(path: Path) -> bool:
    """True when the library finds all 21 objects' mesh files in ``path`` (either layout)."""
    from ycb_grasp.sim.objects import NAMES, find_model_files, spec

    try:
        return all(find_model_files(path, spec(n)) for n in NAMES)
    except Exception:  # the library's missing-model error, or an unreadable folder
        return False


def _find_models() -> tuple[Path | None, list[str]]:
    """The first candidate folder holding all 21 models, and every place looked at."""
    from ycb_grasp.sim.objects import default_cache_dir

    candidates = [(os.environ.get("YCB_GRASP_TEST_MODELS"), "$YCB_GRASP_TEST_MODELS"),
                  (os.environ.get("YCB_GRASP_MODELS"), "$YCB_GRASP_MODELS"),
                  (REPO.parent / "shared" / "ycb", "../shared/ycb"),
                  (default_cache_dir(), "the download cache")]
    looked = []
    for path, origin in candidates:
        if path:
            looked.append(f"{path} ({origin})")
            if Path(path).is_dir() and _complete(Path(path)):
                return Path(path), looked
    return None, looked


SHARED_YCB, _LOOKED = _find_models()
if SHARED_YCB is not None:
    os.environ["YCB_GRASP_MODELS"] = str(SHARED_YCB)  # the library (and subprocesses) use the same copy


@pytest.fixture(scope="session")
def ycb_root() -> Path:
    if SHARED_YCB is None:
        pytest.fail("YCB models not found; looked in " + ", ".join(_LOOKED)
                    + ". Run `ycb-grasp download-assets` or set YCB_GRASP_MODELS to a folder holding the 21 models")
    return SHARED_YCB
