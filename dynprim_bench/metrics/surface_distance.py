"""Exact point-to-surface distances with open3d's ray-casting scene, for a Chamfer distance
without sampling noise on the side that is measured against (`mesh.variant=raycast`).

open3d is optional (`pip install open3d-cpu`, or `.[surface]`); `available()` says whether it
imports, and the harness names the missing package otherwise.
"""
from __future__ import annotations

import numpy as np


def available() -> bool:
    try:
        import open3d  # noqa: F401
    except ImportError:
        return False
    return True


def distance_to_surface(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unsigned Euclidean distance [N] from each point [N, 3] to the nearest point of the triangle
    mesh (vertices [V, 3], faces [F, 3]), exact up to float32 (open3d RaycastingScene's
    compute_distance), scene units."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.ascontiguousarray(vertices, np.float32)),
                        o3d.core.Tensor(np.ascontiguousarray(faces, np.uint32)))
    return scene.compute_distance(o3d.core.Tensor(np.ascontiguousarray(points, np.float32))).numpy().astype(np.float64)


def chamfer_to_surface(pred_points: np.ndarray, pred_v: np.ndarray, pred_f: np.ndarray,
                       gt_points: np.ndarray, gt_v: np.ndarray, gt_f: np.ndarray) -> float:
    """0.5 * (mean_{p in pred_points} d(p, GT surface)^2 + mean_{g in gt_points} d(g, pred surface)^2):
    the Chamfer distance of `geometry.chamfer_distance` with each sample's nearest *sample* of the
    other mesh replaced by the nearest point of its surface (scene units^2; identical meshes give 0
    whatever the samples)."""
    return float(0.5 * (np.mean(distance_to_surface(pred_points, gt_v, gt_f) ** 2)
                        + np.mean(distance_to_surface(gt_points, pred_v, pred_f) ** 2)))
