"""`dgmesh`: DG-Mesh's exported meshes.

    method=dgmesh method.path=<model_path> [method.coords=yup]

Reads <path>/dynamic_mesh/frame_{i}.ply, frame i at t = i/N for N files (DG-Mesh's export
convention, t = i/200 for 200 frames). Frames are paired by parsed index (DG-Mesh's released
evaluation sorts file names lexicographically, frame_10 before frame_2; we warn where that
differs). Coordinates are DG-Mesh's: rotated from Blender Z-up by (x, y, z) -> (x, z, -y)
(`rotate_mtx_dgmesh`), undone here (coords=yup). DG-Mesh's topology changes per frame, so unless
the meshes happen to be consistent it is reported not applicable for CD_d / EMD_d and tracking
(its deformation networks are not read).
"""
from __future__ import annotations

import numpy as np

from .mesh_sequence import MeshSequence


class DGMesh(MeshSequence):
    name = "dgmesh"
    default_options = {"path": None, "coords": "yup", "times": None}
    subfolder = "dynamic_mesh"

    def frame_times(self, files):
        if self.options.get("times"):
            return super().frame_times(files)
        return np.arange(len(files)) / len(files)
