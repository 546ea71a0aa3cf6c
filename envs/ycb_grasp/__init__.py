"""YCBGrasp: a MuJoCo tabletop with the 21 YCB-Video objects and a parallel-jaw gripper.

Importing this package registers ``YCBGrasp-v0`` with Gymnasium; ``gym.make("ycb_grasp:YCBGrasp-v0")``
imports it on demand. The env class is :class:`ycb_grasp.env.YCBGraspEnv` (imported lazily, so
importing the package stays cheap).

Rendering is headless: unless ``MUJOCO_GL`` is already set, importing this package sets it to
``egl`` (before MuJoCo is imported), so off-screen rendering works on machines without a display.
Set ``MUJOCO_GL=osmesa`` (or ``glfw`` with a display) beforehand to choose another backend.

Threads: unless ``OMP_WAIT_POLICY`` is already set, importing this package sets it to ``PASSIVE``
(before torch is imported), so the estimator's OpenMP threads sleep instead of spinning between
frames: spinning threads steal the core MuJoCo renders on (measured: a 2-thread forward took
77 ms alone and 1223 ms while another process held a core; 77 ms with ``PASSIVE``). It only
takes effect when ``ycb_grasp`` is imported before torch. (The YOLOPose estimators run on
OpenVINO's own threads by default; ``PASSIVE`` matters for ``runtime="torch"`` and plugins.)
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import gymnasium  # noqa: E402

from ycb_grasp.sim.objects import CATALOG, NAMES, ModelsNotFoundError, ObjectModel, load_model, load_models, spec

ENV_ID = "YCBGrasp-v0"
#: TimeLimit of ee_delta episodes (20 s of simulated time at 10 Hz); grasp-mode episodes end after 1 step.
MAX_EPISODE_STEPS = 200

#: The same env under the package's namespace, as third-party envs register (``gym.make("ycb_grasp/YCBGrasp-v0")``).
NAMESPACED_ID = f"ycb_grasp/{ENV_ID}"
for _id in (ENV_ID, NAMESPACED_ID):
    if _id not in gymnasium.registry:
        gymnasium.register(id=_id, entry_point="ycb_grasp.env:YCBGraspEnv", max_episode_steps=MAX_EPISODE_STEPS)

#: The clear-the-table task (:mod:`ycb_grasp.clear_env`); its episodes end by its own attempt budget.
CLEAR_ENV_ID = "YCBClear-v0"
for _id in (CLEAR_ENV_ID, f"ycb_grasp/{CLEAR_ENV_ID}"):
    if _id not in gymnasium.registry:
        gymnasium.register(id=_id, entry_point="ycb_grasp.clear_env:YCBClearEnv")

__all__ = ["CATALOG", "CLEAR_ENV_ID", "ENV_ID", "MAX_EPISODE_STEPS", "NAMESPACED_ID", "NAMES", "ModelsNotFoundError", "ObjectModel",
           "load_model", "load_models", "spec"]
__version__ = "0.1.0"
