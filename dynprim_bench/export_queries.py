"""Write the canonical query points an external method must track.

    python -m dynprim_bench.export_queries object=door [data_dir=data] [out=queries] [n_points=50000] [seed=0]

Writes <out>/<object>.npz: `points [N, 3]` (surface samples of the GT mesh at the canonical
timestamp, exactly those the harness scores), `canonical_time`, `canonical_index`, `times [T]`
(the timestamps to answer), `face_index [N]`, `barycentric [N, 3]`, `seed`, `n_points`, and a
`schema_version`. Answer with `times [T]` + `points [T, N, 3]` and score with method=tracks.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from . import SCHEMA_VERSION
from .errors import BenchmarkError
from .harness import TrackingConfig
from .io import atomic_write
from .metrics.tracking import points_on_mesh, sample_surface
from .sequence import load_sequence


def export_queries(seq, out: Path, cfg: TrackingConfig) -> Path:
    c = cfg.canonical_index
    fi, bary = sample_surface(seq.gt_vertices[c], seq.gt_faces, cfg.n_points, cfg.seed)
    points = points_on_mesh(seq.gt_vertices[c], seq.gt_faces, fi, bary)
    return atomic_write(out, lambda p: np.savez(open(p, "wb"), points=points, canonical_time=seq.times[c],
                                                canonical_index=c, times=seq.times, face_index=fi, barycentric=bary,
                                                seed=cfg.seed, n_points=cfg.n_points, schema_version=SCHEMA_VERSION))


def main(argv=None) -> int:
    cfg = OmegaConf.merge(OmegaConf.create({"object": "door", "data_dir": "data", "out": "queries",
                                            "n_points": 50_000, "seed": 0, "canonical_index": 0}),
                          OmegaConf.from_dotlist(list(sys.argv[1:] if argv is None else argv)))
    try:
        seq = load_sequence(Path(cfg.data_dir) / cfg.object)
        if not seq.has_gt:
            raise BenchmarkError(f"{seq.root}: no GT meshes, nothing to track")
        path = export_queries(seq, Path(cfg.out) / f"{cfg.object}.npz",
                              TrackingConfig(cfg.n_points, cfg.canonical_index, cfg.seed))
    except BenchmarkError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{cfg.n_points} query points at t = {seq.times[cfg.canonical_index]:.4f} (seed {cfg.seed}) -> {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
