"""YCBGrasp: a MuJoCo tabletop with the 21 YCB-Video objects and a parallel-jaw gripper.

Importing this package registers ``YCBGrasp-v0`` with Gymnasium.
"""

from ycb_grasp.objects import CATALOG, NAMES, ObjectModel, load_model, load_models, spec

__all__ = ["CATALOG", "NAMES", "ObjectModel", "load_model", "load_models", "spec"]
__version__ = "0.1.0"
