"""`mesh_sequence`: a folder of per-frame OBJ/PLY meshes (Ub4D and others), consistent or not.

    method=mesh_sequence method.path=<folder> [method.coords=zup|yup] [method.times=<file>]

Reads every *.ply / *.obj in the folder, ordered by the last integer in the file name. Frame k of
n has time k/(n-1) unless `times` names a JSON file mapping file names (or indices) to times.
Consistent sequences (same vertex count and faces) give CD_d / EMD_d, and tracking by binding each
query point to the nearest face of the canonical-time mesh (barycentric coordinates kept);
inconsistent ones are reported not applicable for both.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import trimesh

from dynprim_bench.adapters import Method, TrackQuery
from dynprim_bench.errors import InconsistentTopologyError, NotApplicable, PredictionError
from dynprim_bench.metrics.tracking import points_on_mesh

from .formats import frame_index, interpolate, require, sorted_frames, to_world


def face_frames(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Orthonormal frames [F, 3, 3] (rows: first edge, in-plane normal to it, face normal)."""
    tri = vertices[faces]
    e1 = tri[:, 1] - tri[:, 0]
    n = np.cross(e1, tri[:, 2] - tri[:, 0])
    e1 = e1 / np.maximum(np.linalg.norm(e1, axis=1, keepdims=True), 1e-12)
    n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return np.stack([e1, np.cross(n, e1), n], axis=1)


class MeshSequence(Method):
    name = "mesh_sequence"
    default_options = {"path": None, "coords": "zup", "times": None}
    subfolder = ""
    process = False  # keep the files' vertices as written (a consistent sequence must not be merged)

    def frame_times(self, files: list[Path]) -> np.ndarray:
        spec = self.options.get("times")
        if spec:
            mapping = json.loads(Path(spec).read_text())
            try:
                return np.array([float(mapping.get(f.name, mapping.get(str(frame_index(f))))) for f in files])
            except TypeError:
                raise PredictionError(f"{spec}: no time for some of the {len(files)} frames") from None
        return np.arange(len(files)) / max(len(files) - 1, 1)

    def fit(self, sequence, workdir):
        if not self.options.get("path"):
            raise PredictionError(f"method {self.name!r} needs method.path=<folder>")
        folder = Path(self.options["path"]) / self.subfolder
        self.files = sorted_frames(folder)
        self.src_times = self.frame_times(self.files)
        verts, faces = [], []
        for f in self.files:
            try:
                m = trimesh.load(f, force="mesh", process=self.process)
            except Exception as exc:  # trimesh raises many kinds on a broken file
                raise PredictionError(f"{f}: cannot be read as a mesh ({exc})") from None
            verts.append(to_world(require(m.vertices, (3,), "vertices", f), self.options.get("coords", "zup")))
            faces.append(np.asarray(m.faces))
        self.consistent = len({len(v) for v in verts}) == 1 and all(
            f.shape == faces[0].shape and np.array_equal(f, faces[0]) for f in faces)
        self.verts, self.faces = (np.stack(verts), faces[0]) if self.consistent else (verts, faces)
        self.seq = sequence

    def _vertices_at(self, times) -> np.ndarray:
        if not self.consistent:
            raise InconsistentTopologyError(
                f"{self.files[0].parent}: topology changes across frames, so it is not a consistent mesh "
                "sequence and is not scored on CD_d / EMD_d or tracked through its meshes")
        return interpolate(self.src_times, self.verts, np.asarray(times))

    def meshes(self, times):
        return self._vertices_at(times), self.faces

    def track(self, query: TrackQuery, times):
        try:
            canon = self._vertices_at([query.canonical_time])[0]
        except InconsistentTopologyError as exc:
            raise NotApplicable(str(exc)) from None
        mesh = trimesh.Trimesh(canon, self.faces, process=False)
        closest, _, face = trimesh.proximity.closest_point(mesh, query.points)
        bary = trimesh.triangles.points_to_barycentric(mesh.triangles[face], closest)
        # the point rides on its face: barycentric position + its offset in the face's own frame
        local = np.einsum("nij,nj->ni", face_frames(canon, self.faces[face]), query.points - closest)
        verts = self._vertices_at(times)
        frames = np.stack([face_frames(v, self.faces[face]) for v in verts])  # [T, N, 3, 3]
        return points_on_mesh(verts, self.faces, face, bary) + np.einsum("tnji,nj->tni", frames, local)

    def info(self):
        return {"path": str(self.options.get("path")), "frames": len(self.files), "consistent": bool(self.consistent),
                "coords": self.options.get("coords")}
