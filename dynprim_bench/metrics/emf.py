"""Effective multi-view factors (DyCheck, "Monocular Dynamic View Synthesis: A Reality Check",
NeurIPS 2022, `dycheck/processors/emf.py`): how much a monocular capture sees the object from
different sides. Pure functions of cameras and GT points.
"""
from __future__ import annotations

import numpy as np

MIN_MOTION = 1e-6  # scene units: frame pairs whose points move less than this are "not moving"


def triangulate_axes(c2w: np.ndarray) -> np.ndarray:
    """The point [3] nearest (least squares) to every camera's optical axis; c2w [T, 4, 4] OpenGL
    (the camera looks along -z). DyCheck's look-at point when none is given."""
    eyes, dirs = c2w[:, :3, 3], -c2w[:, :3, 2]
    dirs = dirs / np.linalg.norm(dirs, axis=-1, keepdims=True)
    proj = np.eye(3)[None] - dirs[:, :, None] * dirs[:, None, :]  # [T, 3, 3] onto each axis' normal plane
    return np.linalg.lstsq(proj.sum(0), np.einsum("tij,tj->i", proj, eyes), rcond=None)[0]


def angular_emf(c2w: np.ndarray, lookat: np.ndarray | None = None) -> float:
    """omega = mean over consecutive frames of the angle between the unit view directions
    d_i = (lookat - eye_i) / |lookat - eye_i|, in degrees per frame (DyCheck multiplies by the frame
    rate; a synthetic sequence has none). c2w [T, 4, 4]; lookat [3] (None: triangulate_axes).
    A still camera gives 0; fewer than two frames give 0."""
    c2w = np.asarray(c2w, dtype=np.float64)
    if len(c2w) < 2:
        return 0.0
    lookat = triangulate_axes(c2w) if lookat is None else np.asarray(lookat, dtype=np.float64)
    d = lookat[None] - c2w[:, :3, 3]
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    cos = np.clip((d[:-1] * d[1:]).sum(-1), -1.0, 1.0)
    return float(np.degrees(np.arccos(cos)).mean())


def full_emf_per_pair(c2w: np.ndarray, points: np.ndarray, min_motion: float = MIN_MOTION) -> np.ndarray:
    """Omega_i = |eye_{i+1} - eye_i| / mean_n |x_{i+1, n} - x_{i, n}| for each consecutive frame
    pair, NaN where the points move less than `min_motion` on average (the object is at rest).
    c2w [T, 4, 4]; points [T, N, 3] the same surface points at every frame (GT tracks). DyCheck
    estimates the point motion with RAFT flow + DPT depth; with GT meshes it is exact here."""
    eyes = np.asarray(c2w, dtype=np.float64)[:, :3, 3]
    cam = np.linalg.norm(np.diff(eyes, axis=0), axis=-1)  # [T-1]
    pts = np.linalg.norm(np.diff(np.asarray(points, dtype=np.float64), axis=0), axis=-1).mean(-1)  # [T-1]
    out = np.full(len(cam), np.nan)
    moving = pts > min_motion
    out[moving] = cam[moving] / pts[moving]
    return out


def full_emf(c2w: np.ndarray, points: np.ndarray, min_motion: float = MIN_MOTION) -> float | None:
    """Omega = the median of full_emf_per_pair over the pairs where the object moves (DyCheck
    takes the mean over pairs; the median is robust to pairs near rest, where the ratio explodes).
    None when the object never moves."""
    ratios = full_emf_per_pair(c2w, points, min_motion)
    ratios = ratios[np.isfinite(ratios)]
    return float(np.median(ratios)) if len(ratios) else None
