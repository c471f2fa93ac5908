"""How many CPU threads torch and the OpenMP kernels use, chosen once per process and recorded.

The count is deterministic for a machine (the cores this process may run on, or OMP_NUM_THREADS /
an explicit `threads=`), never read from the current load: D-Prism's numbers depend on the thread
count (reduction order), so a load-dependent default would make the same command give different
numbers. What protects a run from a busy machine is the wait policy: OpenMP threads that spin
while waiting for a core held by another process slowed a D-Prism run 16x; with
OMP_WAIT_POLICY=PASSIVE they sleep instead (set here unless the user set it; it must be set before
the OpenMP runtime starts, i.e. before torch is imported).
"""
from __future__ import annotations

import os
import sys

_CHOSEN: dict | None = None
_WRITTEN: str | None = None  # the OMP_NUM_THREADS this module set (not the user's: a multirun's next job must not read it as theirs)


def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def configure_threads(requested: int | None = None) -> dict:
    """Set torch's intra-op threads (and OMP_NUM_THREADS for OpenMP code started later) to
    `requested`, else $OMP_NUM_THREADS, else available_cores(). Returns what was chosen and why,
    for logs and metrics.json. Call before importing torch so that the wait policy applies."""
    global _CHOSEN, _WRITTEN
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    env = os.environ.get("OMP_NUM_THREADS")
    if env is not None and env == _WRITTEN:
        env = None
    if requested:
        n, source = int(requested), "threads="
    elif env and env.strip().isdigit() and int(env) > 0:
        n, source = int(env), "OMP_NUM_THREADS"
    else:
        n, source = available_cores(), "available cores"
    os.environ["OMP_NUM_THREADS"] = str(n)  # torch reads it when it is imported later
    _WRITTEN = None if source == "OMP_NUM_THREADS" else str(n)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(n)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
    _CHOSEN = {"threads": n, "source": source, "available_cores": available_cores(),
               "omp_wait_policy": os.environ["OMP_WAIT_POLICY"], "load_average_1min_at_start": round(load, 2)}
    return dict(_CHOSEN)


def describe(info: dict) -> str:
    return (f"threads: {info['threads']} ({info['source']}, OMP_WAIT_POLICY={info['omp_wait_policy']}; "
            f"load average at start {info['load_average_1min_at_start']:.1f} on {info['available_cores']} cores)")


def chosen() -> dict | None:
    return None if _CHOSEN is None else dict(_CHOSEN)
