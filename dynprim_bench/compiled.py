"""Compiled C++ parts (D-Prism's CPU render kernels, the harness's EMD auction solver), built once
at first use with torch.utils.cpp_extension and cached under TORCH_EXTENSIONS_DIR (default
~/.cache/torch_extensions). Where a build fails, the caller gets the reason, one line says so, and
the caller uses its pure-Python path.

torch guards a build with a lock file (`<build dir>/lock`, held open by the building process); a
process killed mid-build leaves it behind and every later process waits on it silently. A lock that
no live process holds open (Linux), or elsewhere one older than STALE_LOCK_SECONDS, is removed
with one line.
"""
from __future__ import annotations

import logging
import os
import time
from pathlib import Path

log = logging.getLogger(__name__)

STALE_LOCK_SECONDS = 300  # a build takes ~30 s here


def lock_holders(lock: Path) -> list[int]:
    """Pids of the processes that hold `lock` open (Linux /proc; [] elsewhere or when unreadable)."""
    target = os.path.realpath(lock)
    pids = []
    for fd_dir in Path("/proc").glob("[0-9]*/fd"):
        try:
            if any(os.readlink(fd) == target for fd in fd_dir.iterdir()):
                pids.append(int(fd_dir.parent.name))
        except OSError:  # the process ended, or is not ours to read
            continue
    return pids


def clear_stale_lock(lock: Path, now: float | None = None) -> str | None:
    """Remove a torch-extension build lock whose owner is gone (where /proc cannot tell: older
    than STALE_LOCK_SECONDS); returns the note printed, or None when there was nothing to do."""
    lock = Path(lock)
    try:
        age = (time.time() if now is None else now) - lock.stat().st_mtime
    except FileNotFoundError:
        return None
    if Path("/proc/self/fd").is_dir():  # Linux: stale when no live process holds it open
        if lock_holders(lock):
            return None
        why = "no live process holds it"
    elif age < STALE_LOCK_SECONDS:
        return None
    else:
        why = f"it is {age:.0f} s old"
    note = f"note: removed a stale build lock {lock} ({why}; a build was interrupted)"
    lock.unlink(missing_ok=True)
    print(note)
    return note


def build_extension(name: str, source: Path | list[Path], what: str, fallback: str, openmp: bool = False):
    """-> (module, None), or (None, reason) after printing `note: <what> unavailable (<reason>); <fallback>`."""
    flags = ["-O3"] + (["-fopenmp"] if openmp else []) + (["-march=x86-64-v2"] if os.uname().machine == "x86_64" else [])
    try:
        from torch.utils.cpp_extension import _get_build_directory, load

        clear_stale_lock(Path(_get_build_directory(name, verbose=False)) / "lock")
        sources = [str(x) for x in (source if isinstance(source, (list, tuple)) else [source])]
        return load(name, sources, extra_cflags=flags, extra_ldflags=["-fopenmp"] if openmp else [], verbose=False), None
    except Exception as exc:  # compiler, ninja or headers missing
        reason = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
        log.warning("%s unavailable (%s); %s", what, reason, fallback)
        print(f"note: {what} unavailable ({reason}); {fallback}")
        return None, reason


class Extension:
    """A compiled part built at its first `load()` (once per process): `load()` returns the module,
    or None with the reason in `failed` after one printed line (the caller falls back)."""

    def __init__(self, name: str, source: Path | list[Path], what: str, fallback: str, openmp: bool = False):
        self._build = (name, source, what, fallback, openmp)
        self.module = None
        self.failed: str | None = None

    def load(self):
        if self.module is None and self.failed is None:
            self.module, self.failed = build_extension(*self._build)
        return self.module
