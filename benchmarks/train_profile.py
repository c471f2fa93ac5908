"""Where a D-Prism training iteration spends its time, per stage, and how busy the cores are.

    python benchmarks/train_profile.py --data data/door                       # 1 and 2 threads, this tree
    python benchmarks/train_profile.py --data data/door --baseline 0adb47a    # the same, before and after
    python benchmarks/train_profile.py --data data/door --baseline 0adb47a --full   # + a whole preset=cpu training each

One table: for each tree (this one, and `--baseline REV` checked out into a temporary git
worktree), thread count and stage (warm-up, main, refine), the seconds per iteration, the share of
the two busiest threads' CPU time (a core each), and the time per part: data draw, deformation
network forward, poses and primitive meshes, bound Gaussians, projection, the compiled render
kernels forward and backward, the rest of the losses, the rest of the backward pass, the
optimizer, the finite check, Gaussian neighbour refresh, adaptive control. Parts are timed
exclusively (a part's time excludes the parts it calls). "small ATen" is the share of the step's
profiled CPU time spent in ATen calls that average under 20 us each: dispatcher and autograd
overhead rather than arithmetic (torch.profiler; its own overhead inflates it a little).

Each case runs in a fresh process with OMP_NUM_THREADS and OMP_WAIT_POLICY=PASSIVE set before
torch starts, as the evaluate CLI sets them. Run it alone on the machine: the numbers of one
invocation are comparable with each other, not with another machine's.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PARTS = ["data draw", "deform net fwd", "poses + meshes fwd", "gaussians fwd", "projection fwd", "kernels fwd",
         "kernels bwd", "losses fwd (rest)", "backward (rest)", "optimizer", "finite check", "neighbours", "control"]
SMALL_CALL_US = 20.0


# ----- the child: one tree, one thread count -----------------------------------------------------
class PartTimer:
    """Exclusive wall time per part of nested, wrapped calls."""

    def __init__(self):
        self.total = dict.fromkeys(PARTS, 0.0)
        self.stack: list[list] = []

    def wrap(self, owner, name: str, part: str) -> None:
        fn = getattr(owner, name, None)
        if fn is None:
            return
        raw = fn.__func__ if isinstance(fn, (staticmethod, classmethod)) else fn
        timer = self

        def timed(*args, **kwargs):
            frame = [part, time.perf_counter(), 0.0]
            timer.stack.append(frame)
            try:
                return raw(*args, **kwargs)
            finally:
                timer.stack.pop()
                spent = time.perf_counter() - frame[1]
                timer.total[part] += spent - frame[2]
                if timer.stack:
                    timer.stack[-1][2] += spent

        is_static = isinstance(owner.__dict__.get(name), staticmethod) if isinstance(owner, type) else False
        setattr(owner, name, staticmethod(timed) if is_static else timed)


def thread_cpu_seconds() -> dict[int, float]:
    ticks = os.sysconf("SC_CLK_TCK")
    out = {}
    for task in Path("/proc/self/task").iterdir():
        try:
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
            out[int(task.name)] = (int(fields[11]) + int(fields[12])) / ticks
        except (OSError, IndexError, ValueError):
            continue
    return out


def install_timers(timer: PartTimer) -> None:
    import torch

    import method.model as model
    from method import deformation, gaussians, primitives, train
    from method.render import cpu_ext, silhouette_torch, splat_torch

    timer.wrap(train.Trainer, "sample_frame", "data draw")
    timer.wrap(train.Trainer, "losses", "losses fwd (rest)")
    timer.wrap(train.Trainer, "_check_finite", "finite check")
    timer.wrap(deformation.DeformNetwork, "forward", "deform net fwd")
    for name in ("apply_offsets", "pose"):
        timer.wrap(model.DPrism, name, "poses + meshes fwd")
    timer.wrap(primitives.Primitives, "world_vertices", "poses + meshes fwd")
    for name in ("centres", "covariances", "colours"):
        timer.wrap(gaussians.BoundGaussians, name, "gaussians fwd")
    timer.wrap(gaussians.BoundGaussians, "refresh_neighbours", "neighbours")
    for mod in (splat_torch, cpu_ext, model, sys.modules["method.render"]):
        timer.wrap(mod, "project_gaussians", "projection fwd")
    for mod in (silhouette_torch, cpu_ext):
        timer.wrap(mod, "_project_faces", "projection fwd")
        timer.wrap(mod, "face_tile_lists", "projection fwd")
    for mod in (splat_torch, cpu_ext):
        timer.wrap(mod, "tile_lists", "projection fwd")
    for cls in ("_View", "_Splat", "_Silhouette"):
        if hasattr(cpu_ext, cls):
            timer.wrap(getattr(cpu_ext, cls), "forward", "kernels fwd")
            timer.wrap(getattr(cpu_ext, cls), "backward", "kernels bwd")
    timer.wrap(torch.Tensor, "backward", "backward (rest)")
    timer.wrap(torch.optim.Adam, "step", "optimizer")


def small_aten_share(trainer, steps: int) -> float:
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(steps):
            trainer.step()
    events = prof.key_averages()
    total = sum(e.self_cpu_time_total for e in events)
    small = sum(e.self_cpu_time_total for e in events
                if e.key.startswith("aten::") and e.self_cpu_time_total / max(e.count, 1) < SMALL_CALL_US)
    return small / max(total, 1e-9)


def child(args) -> None:
    import torch

    from dynprim_bench.sequence import load_sequence
    from method.config import preset
    from method.data import TrainingData
    from method.train import Trainer

    torch.set_num_threads(args.threads)
    seq = load_sequence(args.data)
    cfg = preset("cpu", args.object)
    data = TrainingData.from_sequence(seq, cfg.train.resolution, crop=cfg.train.crop)
    result = {"threads": args.threads, "stages": {}}
    with tempfile.TemporaryDirectory() as tmp:
        if args.full:
            trainer = Trainer(cfg, data, Path(tmp) / "full", progress=False)
            result["full"] = trainer.run()
        trainer = Trainer(cfg, data, Path(tmp) / "run", progress=False)
        timer = PartTimer()
        install_timers(timer)
        t = cfg.train
        for stage, start in (("warm-up", 0), ("main", t.warmup_iters), ("refine", t.warmup_iters + t.main_iters)):
            trainer.iteration, trainer._stage = start, None
            for _ in range(5):
                trainer.step()
            timer.total = dict.fromkeys(PARTS, 0.0)
            cpu0, t0, c0 = thread_cpu_seconds(), time.perf_counter(), time.process_time()
            for _ in range(args.steps):
                trainer.step()
            wall = time.perf_counter() - t0
            cpu1 = thread_cpu_seconds()
            busiest = sorted((cpu1[k] - cpu0.get(k, 0.0) for k in cpu1), reverse=True)[:2] + [0.0, 0.0]
            result["stages"][stage] = {
                "s_per_it": wall / args.steps, "cores_busy": (time.process_time() - c0) / wall,
                "thread_busy": [b / wall for b in busiest[:2]],
                "parts": {k: v / args.steps for k, v in timer.total.items()},
                "small_aten": small_aten_share(trainer, max(args.steps // 4, 5))}
    print("RESULT " + json.dumps(result))


# ----- the parent: trees x thread counts, one table -----------------------------------------------
@contextlib.contextmanager
def tree_at(rev: str | None):
    if rev is None:
        yield ROOT
        return
    tmp = Path(tempfile.mkdtemp(prefix="dprism-baseline-"))
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tmp / "tree"), rev], check=True,
                   capture_output=True)
    try:
        yield tmp / "tree"
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tmp / "tree")], capture_output=True)


def run_case(tree: Path, label: str, threads: int, args) -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "OMP_WAIT_POLICY": "PASSIVE", "PYTHONPATH": str(tree),
           # each tree builds its own copy of the compiled kernels (their sources differ)
           "TORCH_EXTENSIONS_DIR": str(Path.home() / ".cache" / "torch_extensions" / f"profile-{label}")}
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", "--data", str(Path(args.data).resolve()),
           "--object", args.object, "--steps", str(args.steps), "--threads", str(threads)]
    cmd += ["--full"] if args.full and threads == args.full_threads else []
    out = subprocess.run(cmd, env=env, cwd=tree, capture_output=True, text=True)
    line = next((x for x in out.stdout.splitlines() if x.startswith("RESULT ")), None)
    if line is None:
        raise SystemExit(f"{label} at {threads} thread(s) failed:\n{out.stdout[-2000:]}\n{out.stderr[-4000:]}")
    return json.loads(line[len("RESULT "):])


def print_table(rows: list[tuple[str, dict]]) -> None:
    import pandas as pd

    table = []
    for label, res in rows:
        for stage, s in res["stages"].items():
            row = {"tree": label, "threads": res["threads"], "stage": stage, "ms/it": 1e3 * s["s_per_it"],
                   "cores busy": s["cores_busy"], "thread 1": s["thread_busy"][0], "thread 2": s["thread_busy"][1],
                   "small ATen %": 100 * s["small_aten"]}
            row.update({p: 1e3 * v for p, v in s["parts"].items()})
            table.append(row)
    frame = pd.DataFrame(table)
    print("time per part in ms per iteration; cores busy = CPU seconds / wall seconds (2 = both cores)")
    print(frame.set_index(["tree", "threads", "stage"]).T.to_string(float_format=lambda v: f"{v:.2f}"))
    fulls = [(label, res["threads"], res["full"]) for label, res in rows if "full" in res]
    for label, threads, full in fulls:
        print(f"full preset=cpu training, {label}, {threads} thread(s): {full['seconds']:.1f} s "
              f"({full['seconds_per_iteration'] * 1e3:.1f} ms/it over {full['iterations']} iterations)")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", type=Path, default=ROOT / "data" / "door")
    p.add_argument("--object", default="door", help="whose per-object preset settings to take")
    p.add_argument("--steps", type=int, default=60, help="timed iterations per stage")
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--baseline", help="a git revision to measure beside this tree")
    p.add_argument("--full", action="store_true", help="also train the whole preset=cpu schedule once per tree")
    p.add_argument("--full-threads", type=int, default=2, help="the thread count of the --full trainings")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        args.threads = args.threads[0]
        return child(args)
    if not (Path(args.data) / "transforms_train.json").is_file():
        raise SystemExit(f"{args.data}: no built sequence; build it first: python -m generators.build --object {args.object}")
    rows = []
    trees = [(f"baseline {args.baseline}", args.baseline)] if args.baseline else []
    for label, rev in trees + [("this tree", None)]:
        with tree_at(rev) as tree:
            for threads in args.threads:
                rows.append((label, run_case(tree, label.split()[0], threads, args)))
    print_table(rows)


if __name__ == "__main__":
    main()
