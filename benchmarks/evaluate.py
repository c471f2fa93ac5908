"""Harness speed: one 200-frame sequence, tracking (50k points) + CD_d + EMD_d (2048 samples).

    python benchmarks/evaluate.py [--object treasure_box] [--method rigid] [--data DIR]
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from dynprim_bench.adapters import make_method
from dynprim_bench.harness import MeshConfig, RenderConfig, TrackingConfig, evaluate, resolve_emd_solver
from dynprim_bench.sequence import load_sequence
from generators.pipeline import BuildConfig, build_sequence


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--object", default="treasure_box")
    p.add_argument("--method", default="rigid")
    p.add_argument("--frames", type=int, default=200)
    p.add_argument("--data", type=Path, help="an existing sequence folder (default: build one at 64 px)")
    p.add_argument("--emd-solver", default="auto", help="auto (auction where it builds, else pot) | auction | pot | lsa")
    p.add_argument("--emd-stride", type=int, default=1)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = args.data or build_sequence(Path(tmp) / args.object, BuildConfig(frames=args.frames, resolution=64, test_views=2),
                                           object_name=args.object, progress=False)
        start = time.perf_counter()
        seq = load_sequence(root)
        load = time.perf_counter() - start
        method = make_method(args.method)
        method.fit(seq, Path(tmp) / "work")
        resolve_emd_solver(args.emd_solver)  # builds the compiled solver (once, cached) outside the timing
        start = time.perf_counter()
        res = evaluate(seq, method, ["tracking", "mesh"], TrackingConfig(), MeshConfig(emd_solver=args.emd_solver, emd_stride=args.emd_stride),
                       RenderConfig(lpips=[]), progress=False)
        total = time.perf_counter() - start
    print(f"cores: {os.cpu_count()}  sequence: {seq.name}, {len(seq.times)} frames, "
          f"{seq.gt_vertices.shape[1]} GT vertices, {len(seq.gt_faces)} faces  method: {args.method}")
    print(f"load      {load:6.1f} s")
    for stage, sec in res.seconds.items():
        print(f"{stage:9s} {sec:6.1f} s")
    print(f"total     {total:6.1f} s   (tracking 50k points; CD_d 20k samples; EMD_d 2048 samples, stride {args.emd_stride})")
    mesh = res.extra["mesh"]
    print(f"EMD solver: {mesh['emd_solver']}; bound {mesh['emd_bound']:.1e}")
    print({k: round(v, 4) for k, v in res.metrics.items() if v is not None})


if __name__ == "__main__":
    main()
