"""How much of D-Prism's tracking error is the binding: score a finished run with the adapter's
binding and with two oracle bindings. The per-point oracle moves each GT sample with the rigid
motion of the primitive that best explains its GT track: with K primitives it picks, point by
point, the best of K trajectories, so it also rewards motions that are right only by chance in
places. The per-part oracle moves all samples of one GT part with the one primitive that best
explains the part: the score of a binding that got the parts right and used the best motion for
each. Both read GT, so they are ceilings reported beside the score, never the score.

    python benchmarks/dprism_binding_ceiling.py --data data/door --run runs/dprism/door [--options JSON]
        [--out results/dprism/door/binding_ceiling.json]

With --out the rows are also written as JSON (binding_ceiling.json beside a record's metrics.json:
`python -m dynprim_bench.summary` then shows the per-part ceiling beside each shortfall, when the
file's adapter row reproduces the record's score, i.e. it read the record's run).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from dynprim_bench.adapters import TrackQuery, make_method
from dynprim_bench.harness import TrackingConfig
from dynprim_bench.metrics import tracking
from dynprim_bench.sequence import dataset_fingerprint, load_sequence


def candidate_tracks(poses: np.ndarray, canonical: int, points: np.ndarray, owners: np.ndarray) -> np.ndarray:
    """Positions [T, N, 3] of points [N, 3] moved with primitive owners[n]'s rigid motion from
    frame `canonical`; poses [T, K, 4, 4]."""
    rel = poses[:, owners] @ np.linalg.inv(poses[canonical, owners])[None]
    return np.einsum("tnij,nj->tni", rel[..., :3, :3], points) + rel[..., :3, 3]


def primitive_errors(poses: np.ndarray, canonical: int, points: np.ndarray, gt: np.ndarray, alive: np.ndarray) -> np.ndarray:
    """errors[k, n]: mean error over time (scene units) of point n moved with primitive k's motion
    against its GT track gt [T, N, 3]; inf for primitives that are not alive."""
    errors = np.full((len(alive), len(points)), np.inf)
    for k in np.nonzero(alive)[0]:
        errors[k] = np.linalg.norm(candidate_tracks(poses, canonical, points, np.full(len(points), k)) - gt, axis=-1).mean(0)
    return errors


def oracle_owners(errors: np.ndarray) -> np.ndarray:
    """For each point, the primitive whose motion gives the lowest mean error (errors [K, N] of primitive_errors)."""
    return errors.argmin(0)


def part_oracle_owners(errors: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """For each GT part (labels [N]), the one primitive whose motion gives the part's points the
    lowest mean error (errors [K, N] of primitive_errors); owners [N]."""
    owner = np.zeros(errors.shape[1], dtype=np.int64)
    for part in np.unique(labels):
        on = labels == part
        owner[on] = errors[:, on].mean(1).argmin()
    return owner


def scores(pred: np.ndarray, gt: np.ndarray) -> dict:
    err = tracking.tracking_errors(pred, gt)
    return {"EPE": tracking.epe(err), "delta_0.05": tracking.delta_3d(err, 0.05), "delta_0.10": tracking.delta_3d(err, 0.10)}


ROW_LABELS = {"adapter": "adapter binding", "per_point_oracle": "per-point oracle (reads GT)",
              "per_part_oracle": "per-part oracle (reads GT)"}  # the rows' JSON keys and printed names


def ceiling_record(data: Path, n_points: int, rows: dict) -> dict:
    """What --out writes: the rows (keyed as ROW_LABELS), with the sequence folder they were computed
    on (name and dataset fingerprint, as a metrics.json has them)."""
    from dynprim_bench.names import SCHEMA_VERSION

    return {"schema_version": SCHEMA_VERSION, "reads_gt": True, "n_points": n_points,
            "note": "oracle bindings read GT: ceilings to report beside the score, never the score",
            "sequence": {"name": Path(data).name, "fingerprint": dataset_fingerprint(data)}, "rows": rows}


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--run", type=Path, required=True, help="work folder of a finished dprism run")
    p.add_argument("--options", type=json.loads, default={}, help="D-Prism options the run was made with (JSON)")
    p.add_argument("--n-points", type=int, default=TrackingConfig.n_points)
    p.add_argument("--out", type=Path, help="also write the rows as JSON here (results/dprism/<sequence>/binding_ceiling.json)")
    args = p.parse_args()
    seq = load_sequence(args.data)
    method = make_method("dprism", progress=False, seed=0, **args.options)
    method.fit(seq, args.run)  # loads the finished run
    cfg = TrackingConfig(n_points=args.n_points)
    c = cfg.canonical_index
    fi, bary = tracking.sample_surface(seq.gt_vertices[c], seq.gt_faces, cfg.n_points, cfg.seed)
    gt = tracking.points_on_mesh(seq.gt_vertices, seq.gt_faces, fi, bary)
    query = TrackQuery(gt[c].copy(), float(seq.times[c]), fi, bary, cfg.seed)
    poses = method._poses(seq.times)
    errors = primitive_errors(poses, c, gt[c], gt, method.alive)
    rows = {"adapter": scores(method.track(query, seq.times), gt),
            "per_point_oracle": scores(candidate_tracks(poses, c, gt[c], oracle_owners(errors)), gt)}
    if seq.part_labels is not None:
        labels = seq.part_labels[seq.gt_faces[fi, 0]]
        rows["per_part_oracle"] = scores(candidate_tracks(poses, c, gt[c], part_oracle_owners(errors, labels)), gt)
    for name, r in rows.items():
        print(f"{ROW_LABELS[name]:28s} EPE {r['EPE']:.4f}  delta_0.05 {r['delta_0.05']:.4f}  delta_0.10 {r['delta_0.10']:.4f}")
    if args.out:
        from dynprim_bench.io import write_json
        print(f"{write_json(ceiling_record(args.data, cfg.n_points, rows), args.out)}: the rows as JSON")


if __name__ == "__main__":
    main()
