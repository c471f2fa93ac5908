"""A fast certified assignment solver for EMD: Bertsekas' forward auction with epsilon scaling,
compiled C++ (`csrc/auction.cpp`).

POT's network simplex (`geometry.earth_movers_distance(..., solver="pot")`) is the exact reference;
this solver returns an assignment whose total cost exceeds the optimum by at most `gap`, measured
from its own final prices by weak duality (and at most n x eps_end by construction), so the EMD it
gives is certified to within gap / n of the exact value (~6e-10 scene units at M = 2048). At
M = 2048 it takes ~0.2 s per frame where POT takes ~0.6 s (2-core AMD EPYC; `benchmarks/evaluate.py`).
Built once at first use with torch.utils.cpp_extension (cached under TORCH_EXTENSIONS_DIR); where
it cannot build, `available()` is False with one line saying why, and the harness uses POT.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ..compiled import Extension

EPS_END = 1e-9  # scene units: the certified bound on the mean matched distance's excess
_EXTENSION = Extension("dynprim_emd_auction", Path(__file__).with_name("csrc") / "auction.cpp",
                       "compiled EMD auction solver", "EMD uses POT")
load = _EXTENSION.load


def available() -> bool:
    return load() is not None


def auction_assignment(cost: np.ndarray, eps_end: float = EPS_END) -> tuple[np.ndarray, float]:
    """Near-optimal assignment of a square cost matrix [n, n] (rows -> columns).

    Returns (assignment [n], gap): sum_i cost[i, assignment[i]] exceeds the optimum by at most
    `gap` <= n * eps_end (measured from the final prices by weak duality). The phases start at
    eps = max |cost| / 4 and divide it by 6 down to eps_end."""
    module = load()
    if module is None:
        raise RuntimeError(f"compiled EMD auction solver unavailable ({_EXTENSION.failed})")
    C = torch.from_numpy(np.ascontiguousarray(cost, dtype=np.float64))
    scale = float(C.abs().max()) if C.numel() else 0.0
    if scale <= 0:  # every cost 0 (or no rows): any assignment is optimal
        return np.arange(len(C)), 0.0
    prices = torch.zeros(len(C), dtype=torch.float64)
    assignment = module.auction_assign(C, prices, max(scale / 4, eps_end), eps_end, 6.0)
    gap = max(float(module.assignment_gap(C, prices, assignment)), 0.0)
    return assignment.numpy(), gap
