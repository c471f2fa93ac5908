"""Write the canonical query points an external method must track.

    python -m dynprim_bench.export_queries object=door [camera_path=hemisphere|orbit] [data_dir=data]
        [out=queries] [n_points=50000] [seed=0]

Writes <out>/<sequence>.npz (`door.npz`, `door-orbit.npz`): `points [N, 3]` (surface samples of the GT mesh at the canonical
timestamp, exactly those the harness scores), `canonical_time`, `canonical_index`, `times [T]`
(the timestamps to answer), `face_index [N]`, `barycentric [N, 3]`, `seed`, `n_points`, and a
`schema_version` and the sequence's `camera_path`. Answer with `times [T]` + `points [T, N, 3]` and score with method=tracks.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from .cli import read_options
from .errors import BenchmarkError
from .harness import TrackingConfig
from .io import atomic_write
from .metrics.tracking import points_on_mesh, sample_surface
from .names import DEFAULT_REGIME, SCHEMA_VERSION
from .sequence import load_sequence


def export_queries(seq, out: Path, cfg: TrackingConfig) -> Path:
    c = cfg.canonical_index
    fi, bary = sample_surface(seq.gt_vertices[c], seq.gt_faces, cfg.n_points, cfg.seed)
    points = points_on_mesh(seq.gt_vertices[c], seq.gt_faces, fi, bary)
    return atomic_write(out, lambda p: np.savez(open(p, "wb"), points=points, canonical_time=seq.times[c],
                                                canonical_index=c, times=seq.times, face_index=fi, barycentric=bary,
                                                seed=cfg.seed, n_points=cfg.n_points, schema_version=SCHEMA_VERSION,
                                                camera_path=seq.regime))


def main(argv=None) -> int:
    from .evaluate import resolve_sequences

    try:
        cfg = OmegaConf.create(read_options(argv, {"object": "door", "camera_path": DEFAULT_REGIME, "data_dir": "data",
                                                   "out": "queries", "n_points": 50_000, "seed": 0, "canonical_index": 0}))
    except BenchmarkError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        if int(cfg.seed) < 0:
            raise BenchmarkError(f"seed must be >= 0 (got {cfg.seed})")
        names = resolve_sequences(Path(cfg.data_dir), str(cfg.object), str(cfg.camera_path))
        if len(names) != 1:
            raise BenchmarkError(f"export_queries writes one sequence at a time; {cfg.object} with camera_path="
                                 f"{cfg.camera_path} names {len(names)} ({', '.join(names)})")
        seq = load_sequence(Path(cfg.data_dir) / names[0])
        if not seq.has_gt:
            raise BenchmarkError(f"{seq.root}: no GT meshes, nothing to track")
        if not 0 <= int(cfg.canonical_index) < len(seq.times) or int(cfg.n_points) < 1:
            raise BenchmarkError(f"canonical_index must be in [0, {len(seq.times) - 1}] and n_points >= 1 "
                                 f"(got {cfg.canonical_index}, {cfg.n_points})")
        path = export_queries(seq, Path(cfg.out) / f"{names[0]}.npz",
                              TrackingConfig(cfg.n_points, cfg.canonical_index, cfg.seed))
    except BenchmarkError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: out={cfg.out}: cannot write ({exc.strerror})", file=sys.stderr)
        return 2
    print(f"{cfg.n_points} query points at t = {seq.times[cfg.canonical_index]:.4f} (seed {cfg.seed}) -> {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
