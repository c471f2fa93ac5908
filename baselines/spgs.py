"""`spgs`: SP-GS (superpoint Gaussians) from its training outputs.

    method=spgs method.path=<model_path> [method.iteration=N] [method.coords=zup]

Reads point_cloud/iteration_N/point_cloud.ply (canonical Gaussian centres) and
deform/iteration_N/deform.pth = [deform state, superpoint state], the superpoint state holding
`p2sp [P]` (the superpoint of each Gaussian), `sp_delta_r [F, M, 3]` (so(3) rotation vectors) and
`sp_delta_t [F, M, 3]` per training frame, and `train_times [F]` (the frames' times; without it
frame i is at t = i/(F-1)). Motion:
x_t = exp(dr_t[p2sp]) x_c + dt_t[p2sp], linear between frames. A query point takes the superpoint
of its nearest Gaussian at the canonical time and moves rigidly with it. N defaults to the highest
iteration present.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import torch
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from dynprim_bench.adapters import Method, TrackQuery
from dynprim_bench.errors import PredictionError

from .formats import interpolate, require, to_world, from_world


class SPGS(Method):
    name = "spgs"
    default_options = {"path": None, "iteration": None, "coords": "zup"}

    def _iteration(self, root: Path) -> int:
        if self.options.get("iteration") is not None:
            return int(self.options["iteration"])
        its = [int(m.group(1)) for p in (root / "point_cloud").glob("iteration_*") if (m := re.match(r"iteration_(\d+)", p.name))]
        if not its:
            raise PredictionError(f"{root / 'point_cloud'}: no iteration_N folders")
        return max(its)

    def fit(self, sequence, workdir):
        if not self.options.get("path"):
            raise PredictionError("method 'spgs' needs method.path=<model_path>")
        root = Path(self.options["path"])
        it = self._iteration(root)
        ply = root / "point_cloud" / f"iteration_{it}" / "point_cloud.ply"
        pth = root / "deform" / f"iteration_{it}" / "deform.pth"
        for f in (ply, pth):
            if not f.is_file():
                raise PredictionError(f"{f}: missing")
        self.xc = require(trimesh.load(ply, process=False).vertices, (3,), "Gaussian centres", ply)  # SP-GS's coords
        try:
            state = torch.load(pth, map_location="cpu", weights_only=True)
        except Exception as exc:
            raise PredictionError(f"{pth}: cannot be loaded ({type(exc).__name__}: {exc})") from None
        if not isinstance(state, (list, tuple)) or len(state) < 2 or not isinstance(state[1], dict):
            raise PredictionError(f"{pth}: expected [deform state, superpoint state]")
        sp = state[1]
        missing = [k for k in ("p2sp", "sp_delta_r", "sp_delta_t") if k not in sp]
        if missing:
            raise PredictionError(f"{pth}: superpoint state lacks {missing}")
        self.p2sp = np.asarray(sp["p2sp"]).astype(np.int64).reshape(-1)
        self.dr = require(np.asarray(sp["sp_delta_r"]), (3,), "sp_delta_r", pth)
        self.dt = require(np.asarray(sp["sp_delta_t"]), (3,), "sp_delta_t", pth)
        if len(self.p2sp) != len(self.xc) or self.dr.shape != self.dt.shape or self.dr.ndim != 3:
            raise PredictionError(f"{pth}: p2sp {self.p2sp.shape} for {len(self.xc)} Gaussians, "
                                  f"sp_delta_r {self.dr.shape}, sp_delta_t {self.dt.shape} (expected [F, M, 3])")
        if self.p2sp.max() >= self.dr.shape[1] or self.p2sp.min() < 0:
            raise PredictionError(f"{pth}: p2sp points past the {self.dr.shape[1]} superpoints")
        if "train_times" in sp:  # SP-GS saves the training frames' times (unique(fids)) with its deformation
            self.frame_times = np.asarray(sp["train_times"], dtype=np.float64).reshape(-1)
            if len(self.frame_times) != self.dr.shape[0] or np.any(np.diff(self.frame_times) <= 0):
                raise PredictionError(f"{pth}: train_times has {len(self.frame_times)} values (increasing) for "
                                      f"{self.dr.shape[0]} frames of sp_delta_r")
        else:
            self.frame_times = np.arange(self.dr.shape[0]) / max(self.dr.shape[0] - 1, 1)
        self.coords = self.options.get("coords", "zup")

    def _motion(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Superpoint rotations [M, 3, 3] and translations [M, 3] at time t (SP-GS coordinates)."""
        dr = interpolate(self.frame_times, self.dr, np.array([t]))[0]
        dt = interpolate(self.frame_times, self.dt, np.array([t]))[0]
        return Rotation.from_rotvec(dr).as_matrix(), dt

    def track(self, query: TrackQuery, times):
        pts = from_world(query.points, self.coords)
        Rc, tc = self._motion(query.canonical_time)
        gauss_c = np.einsum("nij,nj->ni", Rc[self.p2sp], self.xc) + tc[self.p2sp]
        _, nearest = cKDTree(gauss_c).query(pts)
        sp = self.p2sp[nearest]
        canon = np.einsum("nji,nj->ni", Rc[sp], pts - tc[sp])  # R^T (x - t)
        out = []
        for t in times:
            R, d = self._motion(float(t))
            out.append(np.einsum("nij,nj->ni", R[sp], canon) + d[sp])
        return to_world(np.stack(out), self.coords)
