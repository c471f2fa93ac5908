"""Dynamic Chamfer (CD_d) and Earth Mover's (EMD_d) distances, per frame.

The per-frame values are averaged over frames by the harness. Conventions follow DG-Mesh's
released `mesh_evaluation.py` (the source of the compared numbers) unless stated.
"""
from __future__ import annotations

import numpy as np
import trimesh
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from ..errors import InconsistentTopologyError


def chamfer_distance(a: np.ndarray, b: np.ndarray) -> float:
    """0.5 * (mean_{x in a} min_{y in b} ||x - y||^2 + mean_{y in b} min_{x in a} ||x - y||^2).

    a [N, 3], b [M, 3]; squared L2, symmetric, scene units^2, lower is better. This is DG-Mesh's
    formula (chamferdist with point_reduction="mean", both directions, halved). Identical sets give 0.
    """
    if len(a) == 0 or len(b) == 0:
        raise ValueError("chamfer_distance of an empty point set")
    d_ab, _ = cKDTree(b).query(a)
    d_ba, _ = cKDTree(a).query(b)
    return float(0.5 * (np.mean(d_ab ** 2) + np.mean(d_ba ** 2)))


def shared_points(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Boolean masks over a [M, 3] and b [M, 3] of a largest one-to-one pairing of bit-identical
    rows (a multiset intersection)."""
    shared_a, shared_b = np.zeros(len(a), bool), np.zeros(len(b), bool)
    free: dict[bytes, list[int]] = {}
    for j, row in enumerate(np.ascontiguousarray(b, dtype=np.float64)):
        free.setdefault(row.tobytes(), []).append(j)
    for i, row in enumerate(np.ascontiguousarray(a, dtype=np.float64)):
        js = free.get(row.tobytes())
        if js:
            shared_a[i], shared_b[js.pop()] = True, True
    return shared_a, shared_b


EMD_SOLVERS = ("auction", "pot", "lsa")
# POT's default cap (1e5 simplex iterations) stops short of the optimum from M ~ 4096 samples on
# (mesh sets: 0.1747 instead of 0.1742 at 4096, 0.1767 instead of 0.1709 at 8192); the cap here
# only guards against a runaway solve, and a solve that still stops short is an error.
POT_MAX_ITERATIONS = 10 ** 9


def earth_movers_distance(a: np.ndarray, b: np.ndarray, solver: str = "pot") -> float:
    """EMD between two equal-size point sets with uniform weights: the mean Euclidean (unsquared)
    distance of the optimal one-to-one matching, scene units, lower is better. See
    `earth_movers_distance_bounded` for the solvers; a permutation of `a` as `b` gives exactly 0."""
    return earth_movers_distance_bounded(a, b, solver)[0]


def earth_movers_distance_bounded(a: np.ndarray, b: np.ndarray, solver: str = "pot") -> tuple[float, float]:
    """(EMD, bound): EMD as `earth_movers_distance`, and how far above the exact value it can be.

    a, b [M, 3]. With uniform weights and equal sizes the optimal transport plan is a permutation,
    so the assignment problem is exact: "pot" (POT's network simplex `ot.emd`, run to the optimum or
    a RuntimeError, see POT_MAX_ITERATIONS) and "lsa" (scipy's linear_sum_assignment) solve it
    exactly (bound 0); "auction" (`emd_auction`, compiled C++)
    returns a matching whose mean distance exceeds the optimum by at most `bound`, certified by
    duality (~1e-9 scene units), ~3x faster than POT at M = 2048. Points present in both sets are
    matched to each other first: with a metric cost, W1 depends only on the difference of the two
    measures (Kantorovich-Rubinstein), so mass shared by both stays put in an optimal plan and the
    rest is solved alone, still exactly (samples of a part that a prediction has exactly right
    coincide, as both meshes are sampled with the same seed).
    """
    if a.shape != b.shape:
        raise ValueError(f"EMD needs equal-size sets, got {a.shape} and {b.shape}")
    if solver not in EMD_SOLVERS:
        raise ValueError(f"unknown EMD solver {solver!r} ({', '.join(EMD_SOLVERS)})")
    n = len(a)
    shared_a, shared_b = shared_points(a, b)
    a, b = a[~shared_a], b[~shared_b]
    if len(a) == 0:
        return 0.0, 0.0
    cost = cdist(a, b)
    if solver == "lsa":
        rows, cols = linear_sum_assignment(cost)
        return float(cost[rows, cols].sum() / n), 0.0
    if solver == "auction":
        from .emd_auction import auction_assignment

        cols, gap = auction_assignment(cost)
        return float(cost[np.arange(len(a)), cols].sum() / n), gap / n
    import ot

    w = np.full(len(a), 1.0 / len(a))
    plan, log = ot.emd(w, w, cost, numItermax=POT_MAX_ITERATIONS, log=True)
    if log["result_code"] != 1:
        raise RuntimeError(f"POT's network simplex did not reach the optimum on {len(a)} points: {log['warning']}")
    return float(np.sum(plan * cost) * len(a) / n), 0.0


def loaded_like_trimesh(vertices: np.ndarray, faces: np.ndarray) -> trimesh.Trimesh:
    """The mesh as `trimesh.load` gives it by default (process=True: duplicate vertices merged),
    which is what DG-Mesh's evaluation scores."""
    return trimesh.Trimesh(np.asarray(vertices, np.float64), np.asarray(faces), process=True)


def surface_points(vertices: np.ndarray, faces: np.ndarray, n: int, seed: int) -> np.ndarray:
    """n area-weighted surface samples [n, 3] of one mesh (trimesh, integer seed)."""
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    points, _ = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return np.asarray(points)


def check_consistent(vertices: np.ndarray | list, faces: np.ndarray | list, what: str) -> None:
    """Raise InconsistentTopologyError unless every frame has the same vertex count and faces.
    vertices: [T, V, 3] array (consistent by construction) or a list of per-frame arrays;
    faces: [F, 3] (shared) or a list of per-frame face arrays."""
    if isinstance(faces, list):
        first = np.asarray(faces[0])
        for i, f in enumerate(faces[1:], 1):
            if np.shape(f) != first.shape or not np.array_equal(f, first):
                raise InconsistentTopologyError(
                    f"{what}: faces of frame {i} differ from frame 0, so it is not a consistent mesh "
                    "sequence and is not scored on CD_d / EMD_d")
    if isinstance(vertices, list):
        counts = {len(v) for v in vertices}
        if len(counts) > 1:
            raise InconsistentTopologyError(
                f"{what}: vertex count changes across frames ({sorted(counts)[:4]}...), so it is not a "
                "consistent mesh sequence and is not scored on CD_d / EMD_d")
