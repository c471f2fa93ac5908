"""`dgmesh`: DG-Mesh's exported meshes.

    method=dgmesh method.path=<model_path> [method.coords=zup|yup]

Reads <path>/dynamic_mesh/frame_{i}.ply, frame i at t = i/N for N files (DG-Mesh's export
convention, t = i/200 for 200 frames). Frames are paired by parsed index (DG-Mesh's released
evaluation sorts file names lexicographically, frame_10 before frame_2; we warn where that
differs). Coordinates: DG-Mesh writes its meshes in the world of transforms_*.json (its renderer
draws them with the unrotated Blender c2w); it applies `rotate_mtx_dgmesh` ((x, y, z) -> (x, z, -y))
only inside its mesh_evaluation.py, to meet its own Y-up ground truth. Our GT is in that same
Z-up transforms world, so the default is coords=zup (no rotation); coords=yup undoes the rotation
for meshes that went through it. Meshes load with trimesh's default processing (duplicate vertices
merged), as DG-Mesh's evaluation loads them. DG-Mesh's topology changes per frame, so unless
the meshes happen to be consistent it is reported not applicable for CD_d / EMD_d and tracking
(its deformation networks are not read).
"""
from __future__ import annotations

import numpy as np

from .mesh_sequence import MeshSequence


class DGMesh(MeshSequence):
    name = "dgmesh"
    default_options = {"path": None, "coords": "zup", "times": None}
    process = True  # trimesh.load(process=True), as DG-Mesh's mesh_evaluation.py
    subfolder = "dynamic_mesh"

    def frame_times(self, files):
        if self.options.get("times"):
            return super().frame_times(files)
        return np.arange(len(files)) / len(files)
