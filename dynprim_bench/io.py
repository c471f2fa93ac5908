"""Atomic writers for result files (JSON with a numpy-aware encoder, CSV, figures) and result
folders written as a unit."""
from __future__ import annotations

import json
import math
import os
import shutil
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


# What one evaluation writes into its result folder; anything else there (a diagnostic's file
# beside the record) is kept when the folder is replaced.
RUN_FILES = frozenset({"metrics.json", "per_frame.csv", "per_frame.png", "per_point_errors.npz", "plan_view.png"})


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _owner(path: Path) -> int | None:
    tail = path.name.rsplit("-", 1)[-1]
    return int(tail) if tail.isdigit() else None


def recover_result_folder(out) -> list[str]:
    """Tidy what an interrupted `publish_folder` of `out` left (its process gone): a staging folder
    `.<name>.partial-<pid>` is removed; a previous result `.<name>.old-<pid>` is put back where
    `out` is missing, else removed. Returns one note per folder handled."""
    out, notes = Path(out), []
    if not out.parent.is_dir():
        return notes
    for kind in ("partial", "old"):
        for path in sorted(out.parent.glob(f".{out.name}.{kind}-*")):
            pid = _owner(path)
            if pid is None or _pid_alive(pid):
                continue
            if kind == "old" and not out.exists():
                os.replace(path, out)
                notes.append(f"{out}: restored the previous result from {path.name} (an interrupted replace)")
            else:
                shutil.rmtree(path, ignore_errors=True)
                notes.append(f"{out.parent}: removed {path.name} (left by an interrupted run)")
    return notes


def staging_folder(out) -> Path:
    """An empty folder beside `out` to write a result into before `publish_folder`."""
    out = Path(out)
    staging = out.with_name(f".{out.name}.partial-{os.getpid()}")
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    return staging


def publish_folder(staging, out) -> Path:
    """Put the complete folder `staging` in place of `out`: readers see the old result or the
    new one, never a mix or a part (between the two renames `out` is briefly absent, and
    `recover_result_folder` puts the old one back if the process dies there). Files of `out`
    that a run does not write (not RUN_FILES) are carried over."""
    staging, out = Path(staging), Path(out)
    if not out.is_dir():
        os.replace(staging, out)
        return out
    for path in out.iterdir():
        if path.name not in RUN_FILES and not (staging / path.name).exists():
            (shutil.copytree if path.is_dir() else shutil.copy2)(path, staging / path.name)
    old = out.with_name(f".{out.name}.old-{os.getpid()}")
    shutil.rmtree(old, ignore_errors=True)
    os.replace(out, old)
    os.replace(staging, out)
    shutil.rmtree(old, ignore_errors=True)
    return out
