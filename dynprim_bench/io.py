"""Atomic writers for result files (JSON with a numpy-aware encoder, CSV, figures)."""
from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np


class NumpyEncoder(json.JSONEncoder):
    def default(self, o):
        if isinstance(o, np.ndarray):
            return o.tolist()
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, Path):
            return str(o)
        return super().default(o)


def atomic_write(path, write) -> Path:
    """Call write(tmp_path), then rename onto `path`: the file is complete or absent."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def _finite_or_none(o):
    if isinstance(o, dict):
        return {k: _finite_or_none(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite_or_none(v) for v in o]
    if isinstance(o, (float, np.floating)) and not math.isfinite(o):
        return None
    return o


def write_json(data, path, nan_as_null: bool = False) -> Path:
    """Sorted-key JSON. NaN/Inf are refused, or written as null with nan_as_null."""
    if nan_as_null:
        data = _finite_or_none(json.loads(json.dumps(data, cls=NumpyEncoder)))
    text = json.dumps(data, indent=2, sort_keys=True, cls=NumpyEncoder, allow_nan=False) + "\n"
    return atomic_write(path, lambda p: Path(p).write_text(text))


def write_csv(frame, path) -> Path:
    return atomic_write(path, lambda p: frame.to_csv(p, index=False))


def write_text(text: str, path) -> Path:
    return atomic_write(path, lambda p: Path(p).write_text(text))


def save_figure(fig, path) -> Path:
    return atomic_write(path, lambda p: fig.savefig(p, format=Path(path).suffix[1:], dpi=120, bbox_inches="tight"))
