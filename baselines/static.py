"""`static`: the canonical GT mesh never moves. What "no motion" scores on every metric."""
from __future__ import annotations

import numpy as np

from dynprim_bench.adapters import Method, TrackQuery


class Static(Method):
    name = "static"

    def fit(self, sequence, workdir):
        self.seq = sequence
        self.canonical = self.options.get("canonical_index", 0)

    def track(self, query: TrackQuery, times):
        return np.broadcast_to(query.points, (len(times),) + query.points.shape).copy()

    def meshes(self, times):
        v = self.seq.gt_vertices[self.canonical]
        return np.broadcast_to(v, (len(times),) + v.shape).copy(), self.seq.gt_faces
