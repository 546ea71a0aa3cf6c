"""Visual meshes in a format MuJoCo decodes.

MuJoCo 4 reads OBJ (and STL/MSH) but has no PLY decoder, so models from the BOP layout
(``obj_0000NN.ply``, millimetres) are converted once to an OBJ with texture coordinates, in
the model frame (bbox-centred, metres), and cached next to the collision parts
(``<cache>/visual/<name>-<mesh sha256>/visual.obj``; written atomically). Official-layout
models are used as they are, placed by the geom offset ``-source_offset``.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import trimesh

from ycb_grasp.sim.collision import cache_dir
from ycb_grasp.sim.objects import ObjectModel


def visual_mesh(model: ObjectModel, root: str | os.PathLike | None = None) -> tuple[Path, np.ndarray]:
    """(OBJ path, geom position) that put the textured mesh in the body = model frame (metres)."""
    if model.mesh_path.suffix.lower() == ".obj":
        return model.mesh_path, -model.source_offset
    base = Path(root) if root is not None else cache_dir().parent
    path = base / "visual" / f"{model.name}-{model.sha256[:16]}" / "visual.obj"
    if not path.is_file():
        mesh = model.trimesh()
        text = trimesh.exchange.obj.export_obj(mesh, include_normals=False, include_color=False,
                                               include_texture=True, write_texture=False)
        text = "\n".join(line for line in text.splitlines() if not line.startswith(("mtllib", "usemtl")))
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".visual-", suffix=".obj", dir=path.parent)
        with os.fdopen(fd, "w") as f:
            f.write(text + "\n")
        os.replace(tmp, path)
    return path, np.zeros(3)
