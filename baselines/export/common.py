"""The parts of the export scripts that need only numpy: reading the query file, moving points
with per-anchor rigid transforms, writing the tracks file (atomically)."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

QUERY_KEYS = ("points", "canonical_time", "canonical_index", "times")


def load_queries(path) -> dict:
    """points [N, 3] at canonical_time (frame canonical_index), times [T], from export_queries."""
    path = Path(path)
    if not path.is_file():
        raise SystemExit(f"error: {path}: no query file (write it with python -m dynprim_bench.export_queries)")
    with np.load(path) as data:
        missing = [k for k in QUERY_KEYS if k not in data.files]
        if missing:
            raise SystemExit(f"error: {path}: not a query file from export_queries (missing {', '.join(missing)})")
        out = {k: np.asarray(data[k]) for k in QUERY_KEYS}
    if out["points"].ndim != 2 or out["points"].shape[1] != 3:
        raise SystemExit(f"error: {path}: points must be [N, 3], got {out['points'].shape}")
    out["canonical_index"] = int(out["canonical_index"])
    out["canonical_time"] = float(out["canonical_time"])
    return out


def follow_anchors(points: np.ndarray, anchors: np.ndarray, transforms: np.ndarray, canonical_index: int) -> np.ndarray:
    """Each point rides the nearest anchor (at the canonical frame) rigidly.

    points [N, 3] at the canonical frame c; anchors [G, 3] at c; transforms [G, T, 3, 4], the map
    A_t of each anchor from its rest pose to frame t. x_t = A_t A_c^-1 x, i.e.
    R_t R_c^T (x - t_c) + t_t. Returns [T, N, 3]."""
    from scipy.spatial import cKDTree

    nearest = cKDTree(anchors).query(points)[1]
    A = transforms[nearest]  # [N, T, 3, 4]
    R_c, t_c = A[:, canonical_index, :, :3], A[:, canonical_index, :, 3]
    rest = np.einsum("nji,nj->ni", R_c, points - t_c)  # R_c^T (x - t_c)
    moved = np.einsum("ntij,nj->nti", A[..., :3], rest) + A[..., 3]
    return np.transpose(moved, (1, 0, 2))


def write_tracks(path, times: np.ndarray, points: np.ndarray) -> Path:
    """times [T] + points [T, N, 3] as the `tracks` adapter reads them; written to a temporary
    sibling and renamed, so an interrupted export leaves no partial file."""
    times, points = np.asarray(times, np.float64).reshape(-1), np.asarray(points, np.float64)
    if points.ndim != 3 or points.shape[0] != len(times) or points.shape[2] != 3:
        raise ValueError(f"points must be [T, N, 3] with T = {len(times)}, got {points.shape}")
    if not np.isfinite(points).all():
        raise ValueError("points hold NaN or inf")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as f:
        np.savez(f, times=times, points=points)
    os.replace(tmp, path)
    return path


def parse_args(doc: str, argv, model: tuple[str, str], repo_help: str, flags: tuple = ()):
    """The scripts' shared command line: --repo (put first on sys.path), the model flag
    (`model` = (flag, help)), --queries, --out, and `flags` (store_true: (flag, help))."""
    import argparse
    import sys

    p = argparse.ArgumentParser(description=doc.split("\n")[0])
    p.add_argument("--repo", required=True, help=repo_help)
    p.add_argument(model[0], required=True, help=model[1])
    p.add_argument("--queries", required=True, help="queries/<sequence>.npz from python -m dynprim_bench.export_queries")
    p.add_argument("--out", required=True, help="the tracks file to write (score it with method=tracks)")
    for flag, help_ in flags:
        p.add_argument(flag, action="store_true", help=help_)
    args = p.parse_args(argv)
    sys.path.insert(0, args.repo)
    return args


def import_peer(module: str, repo: str):
    """The peer's module, or one line naming what is missing (the script runs in its environment)."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise SystemExit(f"error: cannot import {module} from --repo {repo} ({exc}); run this inside that method's "
                         "own environment, with --repo its checkout") from None
