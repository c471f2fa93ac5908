"""Which primitive carries a query point (the tracking answer of a primitive method).

The paper binds each point to its nearest primitive at the canonical time. Where parts touch at
that time (a closed door in its frame, a lid on its chest) primitives of the static part bulge over
the moving part's edges, and the nearest primitive is the wrong one. What the method also has are
its training silhouettes: a point moved with the right primitive's motion projects inside the
training mask of every view at that view's time, a point moved with the wrong one leaves it when
the parts separate. `bind_with_silhouettes` keeps, for each point, the primitives whose motion
keeps it inside (within a tolerance) the most training masks, and among those takes the nearest
(the paper's rule).
"""
from __future__ import annotations

import numpy as np


def project(points: np.ndarray, w2c_gl: np.ndarray, intrinsics: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel coordinates (u, v) and depth, each [N] or [N, k], of points [N, 3] under w2c_gl [4, 4]
    or [k, 4, 4] (OpenGL world-to-camera transforms, possibly composed with motions; the camera
    looks along -z, image v grows downwards). k transforms are one matrix product."""
    rows = np.asarray(w2c_gl)[..., :3, :].reshape(-1, 4)  # [3k, 4]
    c = (points @ rows[:, :3].T + rows[:, 3]).reshape(len(points), *np.shape(w2c_gl)[:-2], 3)
    depth = -c[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = intrinsics[0, 0] * c[..., 0] / depth + intrinsics[0, 2]
        v = -intrinsics[1, 1] * c[..., 1] / depth + intrinsics[1, 2]
    return u, v, depth


def silhouette_counts(points: np.ndarray, rel_poses: np.ndarray, masks: list[np.ndarray], w2c: np.ndarray,
                      intrinsics: np.ndarray, candidates: np.ndarray) -> np.ndarray:
    """counts[k, n] = number of views in which point n, moved with primitive k's motion, lands
    inside the view's mask. points [N, 3] at the canonical time; rel_poses [V, K, 4, 4] each
    primitive's motion from the canonical time to view v's time; masks V boolean [H, W]; w2c
    [V, 4, 4] OpenGL; candidates [K] bool (others get 0). A point outside the image or behind the
    camera counts as outside."""
    counts = np.zeros((rel_poses.shape[1], len(points)), dtype=np.int32)
    ks = np.nonzero(candidates)[0]
    for v, mask in enumerate(masks):
        h, w = mask.shape
        u, y, depth = project(points, w2c[v] @ rel_poses[v, ks], intrinsics)  # [N, k]: every candidate at once
        ok = (depth > 0) & (u >= 0) & (u < w) & (y >= 0) & (y < h)  # False for NaN too
        with np.errstate(invalid="ignore"):  # NaN / inf casts land only where ok is False
            pixel = np.where(ok, y.astype(np.int64) * w + u.astype(np.int64), 0)
        counts[ks] += (ok & mask.ravel()[pixel]).T
    return counts


DEFAULT_TOLERANCE = 0.1  # share of the best mask count a candidate may fall short by


def bind_with_silhouettes(sdf: np.ndarray, counts: np.ndarray, candidates: np.ndarray,
                          tolerance: float = DEFAULT_TOLERANCE) -> np.ndarray:
    """owner[n] = argmin_k sdf[k, n] over the candidate primitives k whose count for point n is at
    least (1 - tolerance) x the highest (sdf [K, N]: signed distance at the canonical time, negative
    inside). A learned motion is not exact: the right primitive's can take a point out of a few
    masks (thin parts, edges), so a strict maximum (tolerance 0) hands the point to a wrong
    primitive that happens to stay inside one view more (docs/2026-12-16c-binding-tolerance.md)."""
    counts = np.where(candidates[:, None], counts, -1)
    best = counts.max(0, keepdims=True)
    return np.where(counts >= (1.0 - tolerance) * best, sdf, np.inf).argmin(0)
