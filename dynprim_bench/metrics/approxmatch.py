"""DG-Mesh's EMD: the approximate matching of `approxmatch.cu` (Fan et al.'s point-set EMD, used by
PointFlow and DG-Mesh as `emd_approx_cuda`), ported to the CPU.

It is not the exact EMD of `geometry.earth_movers_distance`: it is a greedy, annealed soft
matching, and on smooth shapes it reads well above the optimum (a sphere against a stretched
sphere, M = 2048: 0.099 against the exact 0.071). `mesh.variant=dgmesh` uses it so that a DG-Mesh
user gets the number DG-Mesh's own `mesh_evaluation.py` prints.

The algorithm, for point sets a [n, 3] (index k) and b [n, 3] (index l), d_kl = ||a_k - b_l||^2:

    remainL = remainR = 1
    for level in -4^7, -4^6, ..., -4^-1, 0:
        W_kl     = exp(level * d_kl)
        ratioL_k = remainL_k / (1e-9 + sum_l W_kl remainR_l)
        sumR_l   = remainR_l * sum_k W_kl ratioL_k
        ratioR_l = min(remainR_l / (sumR_l + 1e-9), 1) * remainR_l
        remainR_l = max(0, remainR_l - sumR_l)
        match_kl += W_kl ratioL_k ratioR_l
        remainL_k = max(0, remainL_k - sum_l W_kl ratioL_k ratioR_l)
    cost = sum_kl match_kl sqrt(d_kl)          (DG-Mesh reports cost / n)

`approxmatch_reference` is that loop on dense float64 arrays (small n, returns the match);
`approx_emd_numpy` computes the same cost in float32 (as the CUDA kernel) in row blocks,
recomputing W instead of storing the n x n match; `approx_emd` runs the compiled twin
(`csrc/approxmatch.cpp`, OpenMP, built once like `emd_auction`) and falls back to numpy where it
does not build.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..compiled import Extension

LEVELS = tuple(-(4.0 ** j) for j in range(7, -2, -1)) + (0.0,)  # j = 7 .. -1, then 0 (the CUDA loop's j = -2)


def _check(a: np.ndarray, b: np.ndarray) -> None:
    if a.ndim != 2 or a.shape[1] != 3 or a.shape != b.shape:
        raise ValueError(f"approxmatch needs two [n, 3] sets of one size (as DG-Mesh asserts), got {a.shape} and {b.shape}")


def approxmatch_reference(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The soft match [n, n] (rows: a, columns: b) of the module docstring's loop, dense float64."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    _check(a, b)
    d = ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)
    remain_l, remain_r = np.ones(len(a)), np.ones(len(b))
    match = np.zeros_like(d)
    for level in LEVELS:
        w = np.exp(level * d)
        ratio_l = remain_l / (1e-9 + w @ remain_r)
        sum_r = remain_r * (w.T @ ratio_l)
        ratio_r = np.minimum(remain_r / (sum_r + 1e-9), 1.0) * remain_r
        remain_r = np.maximum(0.0, remain_r - sum_r)
        step = w * ratio_l[:, None] * ratio_r[None, :]
        match += step
        remain_l = np.maximum(0.0, remain_l - step.sum(1))
    return match


_EXTENSION = Extension("dynprim_approxmatch", Path(__file__).with_name("csrc") / "approxmatch.cpp",
                       "compiled approxmatch", "DG-Mesh's EMD uses numpy (slower)", openmp=True)
load = _EXTENSION.load


def approx_emd(a: np.ndarray, b: np.ndarray) -> float:
    """DG-Mesh's `emd_approx_cuda(a, b)` = sum_kl match_kl ||a_k - b_l|| / n (module docstring);
    a, b [n, 3], scene units, lower is better. Compiled where it builds, else `approx_emd_numpy`."""
    a, b = np.asarray(a, np.float32), np.asarray(b, np.float32)
    _check(a, b)
    module = load()
    if module is None:
        return approx_emd_numpy(a, b)
    import torch

    return float(module.approx_match_cost(torch.from_numpy(np.ascontiguousarray(a)),
                                          torch.from_numpy(np.ascontiguousarray(b)))) / len(a)


def approx_emd_numpy(a: np.ndarray, b: np.ndarray, block: int = 1024) -> float:
    """`approx_emd` in numpy, float32 like the CUDA kernel, W recomputed per row block; agrees with
    `approxmatch_reference` to float32 rounding."""
    a, b = np.asarray(a, np.float32), np.asarray(b, np.float32)
    _check(a, b)
    n = len(a)
    blocks = [slice(s, min(s + block, n)) for s in range(0, n, block)]
    b_sq = (b * b).sum(1)

    def sq_dist(rows: slice) -> np.ndarray:  # d for a block of a's rows, [r, n]
        ar = a[rows]
        return np.maximum((ar * ar).sum(1)[:, None] + b_sq[None, :] - 2.0 * (ar @ b.T), 0.0)

    remain_l, remain_r = np.ones(n, np.float32), np.ones(n, np.float32)
    cost = 0.0
    for level in LEVELS:
        level = np.float32(level)
        ratio_l = np.empty(n, np.float32)
        col_sum = np.zeros(n, np.float32)  # sum_k W_kl ratioL_k
        for rows in blocks:
            w = np.exp(level * sq_dist(rows))
            ratio_l[rows] = remain_l[rows] / (np.float32(1e-9) + w @ remain_r)
            col_sum += ratio_l[rows] @ w
        sum_r = remain_r * col_sum
        ratio_r = np.minimum(remain_r / (sum_r + np.float32(1e-9)), np.float32(1.0)) * remain_r
        remain_r = np.maximum(np.float32(0.0), remain_r - sum_r)
        for rows in blocks:
            d = sq_dist(rows)
            w = np.exp(level * d) * ratio_r[None, :]  # W_kl ratioR_l
            cost += float(ratio_l[rows] @ (w * np.sqrt(d)).sum(1, dtype=np.float64))
            remain_l[rows] = np.maximum(np.float32(0.0), remain_l[rows] - ratio_l[rows] * w.sum(1))
    return cost / n
