"""`shape_of_motion`: Shape of Motion's tracks, exported point-major.

    method=shape_of_motion method.path=<keypoints.npz> [method.coords=zup]

Shape of Motion stores tracks point-major: `tracks [N, T, 3]` with `times [T]` (its per-Gaussian
SE(3)-basis motion evaluated at the exported query points). They are transposed to the `tracks`
adapter's [T, N, 3] and scored the same way.
"""
from __future__ import annotations

import numpy as np

from dynprim_bench.errors import PredictionError

from .formats import require
from .tracks import Tracks


class ShapeOfMotion(Tracks):
    name = "shape_of_motion"
    keys = ("times", "tracks")

    def load(self) -> dict:
        data = super().load()
        tracks = require(data["tracks"], (3,), "tracks", self.options["path"])
        if tracks.ndim != 3:
            raise PredictionError(f"{self.options['path']}: tracks must be [N, T, 3], got {tracks.shape}")
        data["points"] = np.transpose(tracks, (1, 0, 2))
        return data
