"""D-Prism's paper schedule on a GPU for a few hundred iterations: seconds per iteration and the
loss curve, so a machine with CUDA can check the GPU path in minutes.

    python benchmarks/train_gpu.py --data data/door [--warmup 100 --main 200] [--out gpu_check]

Everything is created on the GPU (torch's default device inside `with torch.device("cuda")`):
the Gaussians render with gsplat (backend `gsplat`), the soft silhouette with the PyTorch
reference on CUDA tensors (the compiled kernel is CPU-only). Without CUDA it says so and exits 2;
`--device cpu` runs the same loop on the CPU (slow; to check the script itself).
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import torch

from dynprim_bench.sequence import load_sequence
from generators.pipeline import BuildConfig, build_sequence
from method.config import apply_overrides, preset
from method.data import TrainingData
from method.train import Trainer


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--data", type=Path, help="a sequence folder (default: a 60-frame door built at 400 px)")
    p.add_argument("--object", default="door")
    p.add_argument("--warmup", type=int, default=100)
    p.add_argument("--main", type=int, default=200)
    p.add_argument("--device", default="cuda")
    p.add_argument("--out", type=Path, default=Path("gpu_check"))
    p.add_argument("--overrides", type=json.loads, default={}, help='D-Prism options as JSON, e.g. {"train": {"resolution": 400}}')
    args = p.parse_args()
    if args.device == "cuda" and not torch.cuda.is_available():
        print("no CUDA device here: this script checks the GPU path (use --device cpu to check the script)")
        return 2
    backend = "gsplat" if args.device == "cuda" else "cpp"
    with tempfile.TemporaryDirectory() as tmp:
        root = args.data if args.data and args.data.is_dir() else build_sequence(
            Path(tmp) / args.object, BuildConfig(frames=60, resolution=400, test_views=2), object_name=args.object, progress=False)
        seq = load_sequence(root)
        cfg = apply_overrides(preset("paper", seq.meta.get("object", args.object)), {
            **args.overrides, "train": {"warmup_iters": args.warmup, "main_iters": args.main, "refine_iters": 0,
                                        "backend": backend, "log_every": 10, "ckpt_every": 10 ** 9,
                                        **args.overrides.get("train", {})}})
        with torch.device(args.device):
            data = TrainingData.from_sequence(seq, cfg.train.resolution, crop=cfg.train.crop)
            trainer = Trainer(cfg, data, Path(tmp) / "run", progress=False)
            print(f"device {args.device}, backend {trainer.backend}, {seq.root}: {cfg.train.resolution} px, "
                  f"{cfg.model.n_primitives} x {cfg.model.n_gs} Gaussians")
            curve, times = [], []
            while trainer.iteration < trainer.total:
                if args.device == "cuda":
                    torch.cuda.synchronize()
                start = time.perf_counter()
                record = trainer.step()
                if args.device == "cuda":
                    torch.cuda.synchronize()
                times.append(time.perf_counter() - start)
                curve.append({"iteration": record["iteration"], "stage": record["stage"], "total": record["total"]})
                if record["iteration"] % 25 == 0:
                    print(f"  it {record['iteration']:5d} {record['stage']:6s} loss {record['total']:.4f}  "
                          f"{sum(times[-25:]) / len(times[-25:]):.3f} s/it", flush=True)
    warm = times[: args.warmup][5:] or times[: args.warmup]
    main_ = times[args.warmup:][5:] or times[args.warmup:]
    summary = {"device": args.device, "backend": backend, "warmup_s_per_it": sum(warm) / max(len(warm), 1),
               "main_s_per_it": sum(main_) / max(len(main_), 1), "curve": curve}
    if args.device == "cuda":
        summary["gpu"] = torch.cuda.get_device_name(0)
        summary["max_memory_gib"] = torch.cuda.max_memory_allocated() / 2 ** 30
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "train_gpu.json").write_text(json.dumps(summary, indent=1))
    print(f"warm-up {summary['warmup_s_per_it']:.3f} s/it, main {summary['main_s_per_it']:.3f} s/it "
          f"-> the paper's 125k iterations ~ {125_000 * summary['main_s_per_it'] / 3600:.1f} h; curve in {args.out / 'train_gpu.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
