"""D-Prism step time alone and beside a busy process, with OpenMP's default wait policy and PASSIVE.

    python benchmarks/threads.py --data data/door [--steps 40] [--threads 2]

Each case runs benchmarks/train_step.py (compiled backend) in a fresh process, because the wait
policy is read once when the OpenMP runtime starts. "busy" starts one pure-Python spinning
process for the case's duration (one core taken, as a second job on a 2-core machine does).
Run it on an otherwise idle machine: the numbers are only comparable within one invocation.
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
from pathlib import Path

STEP_SCRIPT = Path(__file__).with_name("train_step.py")
POLICIES = {"default": None, "PASSIVE": "PASSIVE"}  # default: the runtime's own (libgomp spins first)


def step_times(data: Path, steps: int, threads: int, policy: str | None) -> tuple[float, float]:
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    env["OMP_NUM_THREADS"] = str(threads)
    if policy:
        env["OMP_WAIT_POLICY"] = policy
    out = subprocess.run([sys.executable, str(STEP_SCRIPT), "--data", str(data), "--backends", "cpp",
                          "--steps", str(steps)], env=env, capture_output=True, text=True, check=True).stdout
    found = re.search(r"warm-up ([\d.]+) s/it\s+main ([\d.]+) s/it", out)
    if not found:
        raise RuntimeError(f"unexpected train_step.py output: {out!r}")
    return float(found[1]), float(found[2])


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--steps", type=int, default=40)
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args()
    print(f"| wait policy | machine | warm-up s/it | main s/it |  ({args.threads} threads, {args.steps} steps each)")
    print("| --- | --- | --- | --- |")
    for name, policy in POLICIES.items():
        for busy in (False, True):
            spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if busy else None
            try:
                warm, main_ = step_times(args.data, args.steps, args.threads, policy)
            finally:
                if spinner:
                    spinner.kill()
                    spinner.wait()
            print(f"| {name} | {'beside a spinning process' if busy else 'alone'} | {warm:.3f} | {main_:.3f} |", flush=True)


if __name__ == "__main__":
    main()
