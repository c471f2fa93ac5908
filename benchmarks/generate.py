"""Generator speed: seconds per sequence and frames per second on this machine.

    python benchmarks/generate.py                 # one 200-frame sequence at 400x400
    python benchmarks/generate.py --all --resolution 800   # the six-object default dataset
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from generators.objects import OBJECTS
from generators.pipeline import BuildConfig, build_sequence


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--object", default="treasure_box")
    p.add_argument("--all", action="store_true", help="all six objects")
    p.add_argument("--frames", type=int, default=200)
    p.add_argument("--resolution", type=int, default=400)
    p.add_argument("--test-views", type=int, default=20)
    args = p.parse_args()
    names = OBJECTS if args.all else (args.object,)
    cfg = BuildConfig(frames=args.frames, resolution=args.resolution, test_views=args.test_views)
    images = cfg.frames + cfg.test_views + cfg.val_views
    total = 0.0
    print(f"cores: {os.cpu_count()}  frames: {cfg.frames} (+{cfg.test_views} test, +{cfg.val_views} val)  resolution: {cfg.resolution}")
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            start = time.perf_counter()
            build_sequence(Path(tmp) / name, cfg, object_name=name, progress=False)
            sec = time.perf_counter() - start
            total += sec
            print(f"{name:14s} {sec:7.1f} s/sequence  {images / sec:6.1f} images/s")
    if len(names) > 1:
        print(f"{'total':14s} {total:7.1f} s ({total / 60:.1f} min)")


if __name__ == "__main__":
    main()
