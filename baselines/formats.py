"""Shared pieces of the file-format adapters: axis conventions, frame indices in file names,
time alignment, and the errors that name the file."""
from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np

from dynprim_bench.errors import PredictionError

# Our world is Blender's: Z-up. A Y-up frame (DG-Mesh's rotate_mtx_dgmesh: (x, y, z) -> (x, z, -y))
# maps back by x = x', y = -z', z = y'.
COORDS = {
    "zup": np.eye(3),
    "blender": np.eye(3),
    "yup": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),
}


def to_world(points: np.ndarray, coords: str) -> np.ndarray:
    """Points [..., 3] in the adapter's `coords` convention -> our Z-up world."""
    if coords not in COORDS:
        raise PredictionError(f"unknown coords={coords!r}; use one of {sorted(COORDS)}")
    return points @ COORDS[coords].T


def from_world(points: np.ndarray, coords: str) -> np.ndarray:
    return points @ COORDS[coords]


def frame_index(path: Path) -> int:
    """The last integer in a file name: frame_12.ply -> 12."""
    found = re.findall(r"\d+", Path(path).stem)
    if not found:
        raise PredictionError(f"{path}: no frame index in the file name")
    return int(found[-1])


def sorted_frames(folder: Path, suffixes=(".ply", ".obj")) -> list[Path]:
    """Frame files ordered by their parsed index (warns when that differs from a lexicographic
    sort, which is how DG-Mesh's released evaluation pairs frames: frame_10 before frame_2)."""
    files = [p for p in Path(folder).iterdir() if p.suffix.lower() in suffixes] if Path(folder).is_dir() else []
    if not files:
        raise PredictionError(f"{folder}: no {'/'.join(suffixes)} frame files")
    by_index = sorted(files, key=frame_index)
    indices = [frame_index(p) for p in by_index]
    if len(set(indices)) != len(indices):
        raise PredictionError(f"{folder}: two files share a frame index")
    if [p.name for p in by_index] != sorted(p.name for p in files):
        warnings.warn(f"{folder}: frames paired by parsed index; a lexicographic sort (as DG-Mesh's "
                      "released evaluation does) would pair them differently")
    return by_index


def interpolate(times_src: np.ndarray, values: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Linear interpolation of values [F, ...] given at times_src [F] to times [T] (clamped)."""
    times_src = np.asarray(times_src, np.float64)
    order = np.argsort(times_src)
    times_src, values = times_src[order], values[order]
    i = np.clip(np.searchsorted(times_src, times, side="right") - 1, 0, len(times_src) - 1)
    j = np.minimum(i + 1, len(times_src) - 1)
    span = np.where(j > i, times_src[j] - times_src[i], 1.0)
    w = np.clip((times - times_src[i]) / span, 0.0, 1.0).reshape((-1,) + (1,) * (values.ndim - 1))
    return values[i] * (1 - w) + values[j] * w


def require(array, shape_tail: tuple, what: str, path) -> np.ndarray:
    """array as float64 with trailing dims shape_tail and no NaN, or a PredictionError naming path."""
    try:
        array = np.asarray(array, dtype=np.float64)
    except (TypeError, ValueError):
        raise PredictionError(f"{path}: {what} is not numeric") from None
    if array.shape[len(array.shape) - len(shape_tail):] != tuple(shape_tail) or array.ndim < len(shape_tail):
        raise PredictionError(f"{path}: {what} has shape {array.shape}, expected [..., {', '.join(map(str, shape_tail))}]")
    if not np.isfinite(array).all():
        raise PredictionError(f"{path}: {what} holds NaN/Inf")
    return array


def load_npz(path, keys: tuple[str, ...]) -> dict:
    path = Path(path)
    if not path.is_file():
        raise PredictionError(f"{path}: missing")
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in keys if k not in data.files]
            if missing:
                raise PredictionError(f"{path}: missing key(s) {missing} (has {data.files})")
            return {k: data[k] for k in data.files}
    except (ValueError, OSError) as exc:
        raise PredictionError(f"{path}: not a readable .npz ({exc})") from None
