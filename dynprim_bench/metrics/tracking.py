"""Structured motion tracking accuracy (D-Prism, Sec. "Metrics").

GT tracks are defined by surface samples of the canonical GT mesh: each sample keeps its face
index and barycentric coordinates, and its GT position at time t is the same face and barycentric
coordinates on the GT mesh at t (consistent topology makes this well defined).
"""
from __future__ import annotations

import numpy as np
import trimesh


def sample_surface(vertices: np.ndarray, faces: np.ndarray, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Area-weighted surface samples of one mesh, as (face_index [n] int, barycentric [n, 3]).

    Uses trimesh's `sample_surface` with the given integer seed, so equal inputs give equal samples.
    """
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    points, face_index = trimesh.sample.sample_surface(mesh, n, seed=seed)
    bary = trimesh.triangles.points_to_barycentric(mesh.triangles[face_index], points)
    return face_index.astype(np.int64), bary


def points_on_mesh(vertices: np.ndarray, faces: np.ndarray, face_index: np.ndarray,
                   barycentric: np.ndarray) -> np.ndarray:
    """Positions of (face, barycentric) samples. vertices [V, 3] or [T, V, 3] -> [N, 3] or [T, N, 3]."""
    corners = vertices[..., faces[face_index], :]  # [..., N, 3 corners, 3]
    return np.einsum("...nkd,nk->...nd", corners, barycentric)


def tracking_errors(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Per-(time, point) end-point errors e = ||pred - gt||_2, [T, N] in scene units."""
    if pred.shape != gt.shape:
        raise ValueError(f"prediction shape {pred.shape} != GT shape {gt.shape}")
    return np.linalg.norm(pred - gt, axis=-1)


def epe(errors: np.ndarray) -> float:
    """End-point error: mean of e over all points and timestamps (scene units; lower is better).
    errors [T, N]. Empty input gives NaN."""
    return float(np.mean(errors)) if errors.size else float("nan")


def delta_3d(errors: np.ndarray, threshold: float) -> float:
    """delta_3D^threshold: fraction of (point, time) pairs with e strictly below `threshold`
    (higher is better). errors [T, N]."""
    return float(np.mean(errors < threshold)) if errors.size else float("nan")


def per_frame_epe(errors: np.ndarray) -> np.ndarray:
    """EPE of each timestamp, [T]."""
    return errors.mean(axis=1)


def per_part_epe(errors: np.ndarray, point_parts: np.ndarray, n_parts: int) -> np.ndarray:
    """EPE of the points on each GT part, [n_parts] (NaN for a part with no sample).
    errors [T, N]; point_parts [N] the part index of each sample."""
    out = np.full(n_parts, np.nan)
    for p in range(n_parts):
        sel = point_parts == p
        if sel.any():
            out[p] = errors[:, sel].mean()
    return out
