"""`tracks`: any method, scored by exporting one file.

    python -m dynprim_bench.export_queries object=door      # writes the query points to answer
    method=tracks method.path=<tracks.npz> [method.coords=zup]

The .npz holds `times [T]` and `points [T, N, 3]`: the positions of the N exported query points
(same order) at each time. Times are interpolated linearly onto the GT timestamps. Optionally
`vertices [T, V, 3]` + `faces [F, 3]` give a consistent mesh sequence for CD_d / EMD_d.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from dynprim_bench.adapters import Method, TrackQuery
from dynprim_bench.errors import NotApplicable, PredictionError
from dynprim_bench.sequence import TIME_TOL

from .formats import interpolate, load_npz, require, to_world


class Tracks(Method):
    name = "tracks"
    default_options = {"path": None, "coords": "zup"}
    keys = ("times", "points")

    def load(self) -> dict:
        if not self.options.get("path"):
            raise PredictionError(f"method {self.name!r} needs method.path=<file.npz>")
        return load_npz(self.options["path"], self.keys)

    def fit(self, sequence, workdir):
        path = Path(self.options.get("path") or "")
        data = self.load()
        coords = self.options.get("coords", "zup")
        for key in ("times", "points"):
            kind = np.asarray(data[key]).dtype
            if kind not in (np.float32, np.float64):
                raise PredictionError(f"{path}: {key} are {kind}; store them as float32 or float64 (float16 loses "
                                      "~1e-3 at the scene's scale, integers are not positions)")
        self.times = require(data["times"], (), "times", path).reshape(-1)
        self.points = to_world(require(data["points"], (3,), "points", path), coords)
        if self.points.ndim != 3 or self.points.shape[0] != len(self.times):
            raise PredictionError(f"{path}: points must be [T, N, 3] with T = len(times) = {len(self.times)}, "
                                  f"got {self.points.shape}")
        self.mesh = None
        if "vertices" in data and "faces" in data:
            v = to_world(require(data["vertices"], (3,), "vertices", path), coords)
            self.mesh = (v, np.asarray(data["faces"], dtype=np.int64))
        self.path = path

    def track(self, query: TrackQuery, times):
        if self.points.shape[1] != len(query.points):
            raise PredictionError(f"{self.path}: {self.points.shape[1]} tracks for {len(query.points)} query points "
                                  "(export them with python -m dynprim_bench.export_queries, same seed and n_points)")
        times = np.asarray(times, np.float64)
        lo, hi = float(self.times.min()), float(self.times.max())
        if times.min() < lo - TIME_TOL or times.max() > hi + TIME_TOL:
            raise PredictionError(f"{self.path}: the tracks' times cover [{lo:.4g}, {hi:.4g}], the GT's "
                                  f"[{times.min():.4g}, {times.max():.4g}]: give positions at every GT time "
                                  "(times outside a track's range would be clamped to its ends)")
        return interpolate(self.times, self.points, times)

    def meshes(self, times):
        if self.mesh is None:
            raise NotApplicable(f"{self.path}: no vertices/faces in the tracks file")
        return interpolate(self.times, self.mesh[0], np.asarray(times)), self.mesh[1]
