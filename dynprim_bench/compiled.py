"""Compiled C++ parts (D-Prism's CPU render kernels, the harness's EMD auction solver), built once
at first use with torch.utils.cpp_extension and cached under TORCH_EXTENSIONS_DIR (default
~/.cache/torch_extensions). Where a build fails, the caller gets the reason, one line says so, and
the caller uses its pure-Python path."""
from __future__ import annotations

import logging
import os
from pathlib import Path

log = logging.getLogger(__name__)


def build_extension(name: str, source: Path, what: str, fallback: str, openmp: bool = False):
    """-> (module, None), or (None, reason) after printing `note: <what> unavailable (<reason>); <fallback>`."""
    flags = ["-O3"] + (["-fopenmp"] if openmp else []) + (["-march=x86-64-v2"] if os.uname().machine == "x86_64" else [])
    try:
        from torch.utils.cpp_extension import load

        return load(name, [str(source)], extra_cflags=flags, extra_ldflags=["-fopenmp"] if openmp else [], verbose=False), None
    except Exception as exc:  # compiler, ninja or headers missing
        reason = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
        log.warning("%s unavailable (%s); %s", what, reason, fallback)
        print(f"note: {what} unavailable ({reason}); {fallback}")
        return None, reason
