"""D-Prism training-step speed with each CPU render backend (warm-up and main-stage steps).

    python benchmarks/train_step.py [--data data/door]      # builds a 200-frame door at 200 px if absent
    python benchmarks/train_step.py --data data/door --preset paper --backends cpp   # the paper's schedule
    python benchmarks/train_step.py --data data/pliers --object pliers --backends cpp   # 50 primitives
    python benchmarks/train_step.py --data data/door --backends cpp --options '{"model": {"se3": true}}'
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from dynprim_bench.sequence import load_sequence
from generators.pipeline import BuildConfig, build_sequence
from method.config import apply_overrides, preset
from method.data import TrainingData
from method.train import Trainer


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--data", type=Path)
    p.add_argument("--preset", default="cpu", choices=["cpu", "paper"])
    p.add_argument("--object", default="door", help="whose per-object settings (K, N_gs, s_scene) the preset takes")
    p.add_argument("--backends", nargs="+", default=["cpp", "torch"])
    p.add_argument("--steps", type=int, default=0, help="timed steps per stage (default: 10 compiled, 4 PyTorch)")
    p.add_argument("--options", default="{}", help="D-Prism options over the preset, JSON (as method.* overrides nest)")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = args.data if args.data and args.data.is_dir() else build_sequence(
            Path(tmp) / args.object, BuildConfig(frames=200, resolution=200, test_views=2), object_name=args.object, progress=False)
        seq = load_sequence(root)
        for backend in args.backends:
            options = json.loads(args.options)
            options["train"] = {**options.get("train", {}), "backend": backend}
            cfg = apply_overrides(preset(args.preset, args.object), options)
            tr = Trainer(cfg, TrainingData.from_sequence(seq, cfg.train.resolution, crop=cfg.train.crop), Path(tmp) / backend, progress=False)
            if tr.backend != backend:
                print(f"{backend}: unavailable")
                continue
            rates = []
            for start in (0, cfg.train.warmup_iters):
                tr.iteration, tr._stage = start, None
                tr.step()
                n = args.steps or (10 if backend == "cpp" else 4)
                t0 = time.perf_counter()
                for _ in range(n):
                    tr.step()
                rates.append((time.perf_counter() - t0) / n)
            total = rates[0] * cfg.train.warmup_iters + rates[1] * (tr.total - cfg.train.warmup_iters)
            print(f"{backend:6s} warm-up {rates[0]:.3f} s/it  main {rates[1]:.3f} s/it  -> the {tr.total}-iteration {args.preset} preset ~ {total:.0f} s ({total / 3600:.1f} h)")


if __name__ == "__main__":
    main()
