"""Build Dynamic Primitive Dataset sequences.

    python -m generators.build --object pliers            # paper-like default: 200 frames, 800x800, hemisphere views
    python -m generators.build --object door --camera-path orbit   # the continuous orbit -> data/door-orbit
    python -m generators.build --object all --camera-path all      # both regimes side by side
    python -m generators.build --partnet-dir ~/partnet/10211  # a real PartNet-Mobility object
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

from dynprim_bench.names import DEFAULT_REGIME, REGIMES, sequence_name

from .objects import OBJECTS, UnknownObjectError, build_asset
from .pipeline import BuildConfig, build_sequence, existing_signature
from .urdf import AssetError, check_partnet_folder


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m generators.build", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    src = p.add_mutually_exclusive_group()
    src.add_argument("--object", default="all", help=f"one of {', '.join(OBJECTS)}, or all (default)")
    src.add_argument("--partnet-dir", type=Path, help="a PartNet-Mobility object folder (holds mobility.urdf)")
    p.add_argument("--out", type=Path, default=Path("data"), help="dataset root (default: data/)")
    p.add_argument("--frames", type=int, default=200, help="training timestamps (default 200)")
    p.add_argument("--resolution", type=int, default=800, help="image side in pixels (default 800)")
    p.add_argument("--test-views", type=int, default=20, help="held-out test views (default 20)")
    p.add_argument("--val-views", type=int, default=5, help="validation views (default 5)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--camera-path", default=DEFAULT_REGIME, choices=REGIMES + ("all",),
                   help="training views: hemisphere (an independent view per timestamp, the paper's; default), "
                        "orbit (one continuous path, written to <object>-orbit), or all")
    p.add_argument("--force", action="store_true", help="rebuild sequences that are already complete")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    return p.parse_args(argv)


def fail(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return 2


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.frames < 2 or args.resolution < 8 or args.test_views < 0 or args.val_views < 0:
        return fail("--frames must be >= 2, --resolution >= 8, --test-views/--val-views >= 0")
    if args.partnet_dir is not None:
        try:
            check_partnet_folder(args.partnet_dir)
        except AssetError as exc:
            return fail(str(exc))
        jobs = [(f"partnet_{args.partnet_dir.resolve().name}", args.partnet_dir)]
    else:
        names = list(OBJECTS) if args.object == "all" else [args.object]
        for name in names:
            try:
                if name not in OBJECTS:
                    build_asset(name)  # raises with a suggestion
            except UnknownObjectError as exc:
                return fail(str(exc))
        jobs = [(name, None) for name in names]
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return fail(f"--out {args.out}: cannot create ({exc.strerror})")
    if not os.access(args.out, os.W_OK | os.X_OK):
        return fail(f"--out {args.out}: not writable")

    base = BuildConfig(frames=args.frames, resolution=args.resolution, test_views=args.test_views,
                       val_views=args.val_views, seed=args.seed)
    regimes = REGIMES if args.camera_path == "all" else (args.camera_path,)
    status = 0
    for (name, partnet), regime in ((job, r) for job in jobs for r in regimes):
        cfg = dataclasses.replace(base, camera=dataclasses.replace(base.camera, regime=regime))
        target = args.out / sequence_name(name, regime)
        have = existing_signature(target)
        if have is not None and not args.force:
            if have == cfg.signature():
                print(f"{name}: complete at {target}, skipped (--force rebuilds)")
            else:
                status = fail(f"{target} holds a sequence built with {have}, not {cfg.signature()}; "
                              "use --force to replace it or --out for another root")
            continue
        start = time.perf_counter()
        try:
            build_sequence(target, cfg, object_name=name,
                           partnet_dir=partnet, progress=not args.quiet)
        except AssetError as exc:
            return fail(str(exc))
        print(f"{name} ({regime}): {cfg.frames} frames at {cfg.resolution}px in {time.perf_counter() - start:.1f} s -> {target}")
    return status


if __name__ == "__main__":
    sys.exit(main())
