"""`rigid`: one rigid transform per frame, least-squares fitted to the GT surface (Kabsch on
area-weighted samples). The best any monolithic rigid model can do: it scores what articulation adds."""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from dynprim_bench.adapters import Method, TrackQuery
from dynprim_bench.metrics.tracking import points_on_mesh, sample_surface


def fit_rigid(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """4x4 rigid transform minimising sum ||R src + t - dst||^2 (src, dst [N, 3])."""
    cs, cd = src.mean(0), dst.mean(0)
    rot, _ = Rotation.align_vectors(dst - cd, src - cs)
    T = np.eye(4)
    T[:3, :3] = rot.as_matrix()
    T[:3, 3] = cd - T[:3, :3] @ cs
    return T


class Rigid(Method):
    name = "rigid"

    def fit(self, sequence, workdir):
        self.seq = sequence
        canonical = self.options.get("canonical_index", 0)
        fi, bary = sample_surface(sequence.gt_vertices[canonical], sequence.gt_faces,
                                  int(self.options.get("n_samples", 20000)), seed=int(self.options.get("seed", 0)))
        samples = points_on_mesh(sequence.gt_vertices, sequence.gt_faces, fi, bary)  # [T, S, 3]
        # transform from the canonical frame to each frame
        self.transforms = np.stack([fit_rigid(samples[canonical], s) for s in samples])
        self.canonical = canonical

    def _apply(self, points, times, from_index):
        """Move points given at frame `from_index` to each time: T_t T_from^-1."""
        T = self.transforms[[self.seq.time_index(t) for t in times]] @ np.linalg.inv(self.transforms[from_index])
        return np.einsum("tij,nj->tni", T[:, :3, :3], points) + T[:, None, :3, 3]

    def track(self, query: TrackQuery, times):
        return self._apply(query.points, times, self.seq.time_index(query.canonical_time))

    def meshes(self, times):
        return self._apply(self.seq.gt_vertices[self.canonical], times, self.canonical), self.seq.gt_faces
