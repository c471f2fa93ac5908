"""A measured search over D-Prism options: each named variant trains on each sequence (one at a
time, in its own process), and one table gets config -> EPE, delta_0.05 / 0.10, per-part EPE (the
adapter's default binding), delta_0.10 with the paper's nearest-primitive binding, the oracle-binding ceiling (benchmarks/dprism_binding_ceiling.py; reads GT, a diagnostic), fit time.

    python benchmarks/dprism_sweep.py --data data --objects door,treasure_box \\
        --variant base='{}' --variant res128='{"train": {"resolution": 128}}' --out results/sweeps/name.csv

Rows are appended to --out as they finish (a killed sweep keeps what it measured; a rerun skips the
(variant, sequence) pairs already in the table). Run it alone: the wall times are only comparable
on an otherwise idle machine (the table records the thread count and the load at start).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd


def run_one(data: Path, sequence: str, options: dict, work: Path, with_mesh: bool) -> dict:
    from dynprim_bench.threads import configure_threads

    threads = configure_threads()
    from dynprim_bench.adapters import TrackQuery, make_method
    from dynprim_bench.harness import MeshConfig, RenderConfig, TrackingConfig, evaluate
    from dynprim_bench.metrics import tracking
    from dynprim_bench.sequence import load_sequence

    sys.path.insert(0, str(Path(__file__).parent))
    from dprism_binding_ceiling import candidate_tracks, oracle_owners, primitive_errors, scores

    seq = load_sequence(data / sequence)
    method = make_method("dprism", progress=False, seed=0, **options)
    start = time.perf_counter()
    method.fit(seq, work)
    fit_s = time.perf_counter() - start
    res = evaluate(seq, method, ["tracking"] + (["mesh"] if with_mesh else []), TrackingConfig(), MeshConfig(),
                   RenderConfig(lpips=[]), progress=False)
    cfg = TrackingConfig()
    fi, bary = tracking.sample_surface(seq.gt_vertices[0], seq.gt_faces, cfg.n_points, cfg.seed)
    gt = tracking.points_on_mesh(seq.gt_vertices, seq.gt_faces, fi, bary)
    method.options["binding"] = "nearest"  # the paper's rule, beside the default
    nearest = scores(method.track(TrackQuery(gt[0].copy(), float(seq.times[0]), fi, bary, cfg.seed), seq.times), gt)
    poses = method._poses(seq.times)
    ceiling = scores(candidate_tracks(poses, 0, gt[0], oracle_owners(primitive_errors(poses, 0, gt[0], gt, method.alive))), gt)
    row = {k: res.metrics.get(k) for k in ("EPE", "delta_0.05", "delta_0.10", "CD_d_1e-3")}
    row.update({f"EPE_{p}": v for p, v in res.extra.get("per_part_EPE", {}).items()})
    row.update({"nearest_bind_delta_0.10": nearest["delta_0.10"], "oracle_bind_delta_0.10": ceiling["delta_0.10"], "oracle_bind_EPE": ceiling["EPE"],
                "fit_s": round(fit_s, 1), "train_s": method.train_info["seconds"], "K_final": int(method.alive.sum()),
                "recycled_units": method.train_info.get("recycled_units", 0),
                "threads": threads["threads"], "load_at_start": threads["load_average_1min_at_start"]})
    return row


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--data", type=Path, default=Path("data"))
    p.add_argument("--objects", default="door", help="comma-separated sequence folder names")
    p.add_argument("--variant", action="append", default=[], help="name=JSON of D-Prism options (repeatable)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--work", type=Path, default=Path("runs/sweeps"))
    p.add_argument("--mesh", action="store_true", help="also score CD_d")
    p.add_argument("--one", nargs=3, metavar=("SEQUENCE", "OPTIONS", "WORK"), help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.one:
        seq, options, work = args.one
        print("ROW " + json.dumps(run_one(args.data, seq, json.loads(options), Path(work), args.mesh)))
        return
    variants = [v.split("=", 1) for v in args.variant] or [["base", "{}"]]
    done = pd.read_csv(args.out) if args.out.is_file() else pd.DataFrame(columns=["variant", "sequence"])
    for name, options in variants:
        for seq in args.objects.split(","):
            if ((done["variant"] == name) & (done["sequence"] == seq)).any():
                continue
            work = args.work / name / seq
            cmd = [sys.executable, __file__, "--data", str(args.data), "--out", str(args.out),
                   "--one", seq, options, str(work)] + (["--mesh"] if args.mesh else [])
            proc = subprocess.run(cmd, capture_output=True, text=True, env=os.environ.copy())
            line = [l for l in proc.stdout.splitlines() if l.startswith("ROW ")]
            if proc.returncode != 0 or not line:
                print(f"{name} / {seq}: failed\n{proc.stderr[-2000:]}", file=sys.stderr)
                continue
            row = {"variant": name, "sequence": seq, **json.loads(line[0][4:]), "options": options}
            done = pd.concat([done, pd.DataFrame([row])], ignore_index=True)
            args.out.parent.mkdir(parents=True, exist_ok=True)
            done.to_csv(args.out, index=False)
            shown = {k: (round(v, 4) if isinstance(v, float) and np.isfinite(v) else v) for k, v in row.items() if k != "options"}
            print(shown, flush=True)


if __name__ == "__main__":
    main()
