"""`movingparts`: MovingParts' per-part rigid motion, exported per time.

    method=movingparts method.path=<parts.npz> [method.coords=zup]

MovingParts works in coordinates normalised to [-1, 1] by the scene box and moves hard part slots
rigidly: back_deform(x, t) = R_b (x - t_b), forw_deform(x_c, t) = R_f^T x_c + t_f. The exported
file holds `times [T]`, `R [T, P, 3, 3]` and `t [T, P, 3]` (the forward transform of each part),
`scene_min [3]`, `scene_max [3]`, and the canonical part slots as `canonical_points [Q, 3]` with
`canonical_labels [Q]` (normalised canonical space). A query point is mapped back to canonical
space under each part's inverse at the canonical time, takes the part whose slot it lands in
(nearest canonical point of that part), and moves forward with it.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation, Slerp

from dynprim_bench.adapters import Method, TrackQuery
from dynprim_bench.errors import PredictionError

from .formats import from_world, interpolate, load_npz, require, to_world


class MovingParts(Method):
    name = "movingparts"
    default_options = {"path": None, "coords": "zup"}

    def fit(self, sequence, workdir):
        path = self.options.get("path")
        if not path:
            raise PredictionError("method 'movingparts' needs method.path=<parts.npz>")
        d = load_npz(path, ("times", "R", "t", "scene_min", "scene_max", "canonical_points", "canonical_labels"))
        self.times = require(d["times"], (), "times", path).reshape(-1)
        self.R = require(d["R"], (3, 3), "R", path)
        self.t = require(d["t"], (3,), "t", path)
        if self.R.ndim != 4 or self.R.shape[:2] != self.t.shape[:2] or self.R.shape[0] != len(self.times):
            raise PredictionError(f"{path}: R {self.R.shape} and t {self.t.shape} must be [T, P, ...] for T = {len(self.times)}")
        self.lo, self.hi = require(d["scene_min"], (3,), "scene_min", path), require(d["scene_max"], (3,), "scene_max", path)
        self.canon = require(d["canonical_points"], (3,), "canonical_points", path)
        self.labels = np.asarray(d["canonical_labels"]).astype(np.int64)
        if len(self.labels) != len(self.canon) or self.labels.max() >= self.R.shape[1]:
            raise PredictionError(f"{path}: canonical_labels must give one of {self.R.shape[1]} parts per canonical point")
        self.trees = {p: cKDTree(self.canon[self.labels == p]) for p in np.unique(self.labels)}
        self.coords = self.options.get("coords", "zup")

    def _normalise(self, x):
        return 2 * (x - self.lo) / (self.hi - self.lo) - 1

    def _denormalise(self, x):
        return (x + 1) / 2 * (self.hi - self.lo) + self.lo

    def _at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Forward R [P, 3, 3] and t [P, 3] at time t (slerp / linear between exported times)."""
        P = self.R.shape[1]
        if len(self.times) == 1:
            return self.R[0], self.t[0]
        tc = float(np.clip(t, self.times.min(), self.times.max()))
        R = np.stack([Slerp(self.times, Rotation.from_matrix(self.R[:, p]))([tc]).as_matrix()[0] for p in range(P)])
        return R, interpolate(self.times, self.t, np.array([tc]))[0]

    def track(self, query: TrackQuery, times):
        x = self._normalise(from_world(query.points, self.coords))
        R0, t0 = self._at(query.canonical_time)
        # candidate canonical positions under each part's inverse: x_c = R (x - t)
        cand = np.einsum("pij,pnj->pni", R0, x[None] - t0[:, None])
        dist = np.full((len(R0), len(x)), np.inf)
        for p, tree in self.trees.items():
            dist[p] = tree.query(cand[p])[0]
        part = dist.argmin(0)
        xc = cand[part, np.arange(len(x))]
        out = []
        for t in times:
            R, tt = self._at(float(t))
            out.append(np.einsum("nji,nj->ni", R[part], xc) + tt[part])  # R^T x_c + t
        return to_world(self._denormalise(np.stack(out)), self.coords)
