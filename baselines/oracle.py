"""`oracle`: answers with the ground truth. Every error is exactly 0; it guards the harness."""
from __future__ import annotations

import numpy as np

from dynprim_bench.adapters import Method, TrackQuery
from dynprim_bench.errors import NotApplicable
from dynprim_bench.metrics.tracking import points_on_mesh


class Oracle(Method):
    name = "oracle"

    def fit(self, sequence, workdir):
        self.seq = sequence

    def _index(self, times):
        return [self.seq.time_index(t) for t in times]

    def track(self, query: TrackQuery, times):
        return points_on_mesh(self.seq.gt_vertices[self._index(times)], self.seq.gt_faces,
                              query.face_index, query.barycentric)

    def meshes(self, times):
        return self.seq.gt_vertices[self._index(times)], self.seq.gt_faces

    def joints(self, query, times):
        """The GT joints (exactly what the harness scores against): every error 0."""
        from dynprim_bench.harness import gt_joints

        if self.seq.part_poses is None:
            raise NotApplicable("oracle: the sequence has no GT part poses")
        idx = self._index(times)
        parts = self.seq.part_labels[self.seq.gt_faces[query.face_index, 0]]
        joints = gt_joints(self.seq, self.seq.time_index(query.canonical_time), parts)
        for j in joints:
            j.values = j.values[idx]
        return joints

    def render(self, c2w, intrinsics, width, height, time):
        for split in self.seq.splits.values():  # the GT image of this exact camera, if any
            for i in range(len(split)):
                if abs(split.times[i] - time) < 1e-6 and np.allclose(split.c2w[i], c2w) and split.width == width:
                    return split.rgb_on(i)
        raise NotApplicable("oracle has no image for this camera")
