"""Writers for every file of a sequence: plain `write_<thing>(data, path)` functions that check
dtype and range and raise on bad data rather than clipping; each writes to a temporary name and
renames, so a file is either complete or absent."""
from __future__ import annotations

from pathlib import Path

import imageio.v3 as iio
import numpy as np
import trimesh

from dynprim_bench.io import atomic_write, write_json  # noqa: F401  (re-exported)

DEPTH_SCALE = 1000.0  # depth PNG value = depth * DEPTH_SCALE (uint16), 0 = no surface


def write_rgba(image: np.ndarray, path) -> Path:
    """RGBA uint8 [H, W, 4] PNG."""
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 4:
        raise ValueError(f"{path}: expected uint8 [H, W, 4], got {image.dtype} {image.shape}")
    return atomic_write(path, lambda p: iio.imwrite(p, image, extension=".png"))


def write_depth(depth: np.ndarray, path) -> Path:
    """Depth float [H, W] in scene units as a uint16 PNG of depth * DEPTH_SCALE."""
    if depth.ndim != 2 or not np.isfinite(depth).all() or depth.min() < 0:
        raise ValueError(f"{path}: depth must be finite, non-negative [H, W]")
    scaled = np.round(depth * DEPTH_SCALE)
    if scaled.max(initial=0) > np.iinfo(np.uint16).max:
        raise ValueError(f"{path}: depth {depth.max():.2f} beyond the uint16 range at scale {DEPTH_SCALE}")
    return atomic_write(path, lambda p: iio.imwrite(p, scaled.astype(np.uint16), extension=".png"))


def write_mesh(vertices: np.ndarray, faces: np.ndarray, path) -> Path:
    """Binary PLY (or OBJ by suffix) of one mesh; vertices [V, 3] float, faces [F, 3] int."""
    if not np.isfinite(vertices).all():
        raise ValueError(f"{path}: vertices hold NaN or Inf")
    if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise ValueError(f"{path}: face index out of range")
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    suffix = Path(path).suffix.lower()
    return atomic_write(path, lambda p: mesh.export(p, file_type=suffix[1:]))


def write_points(points: np.ndarray, colours: np.ndarray, path) -> Path:
    """Point cloud PLY with uint8 RGB colours, as 3DGS-style loaders expect of points3d.ply."""
    if colours.dtype != np.uint8:
        raise ValueError(f"{path}: colours must be uint8")
    cloud = trimesh.PointCloud(points, colors=colours)
    return atomic_write(path, lambda p: cloud.export(p, file_type="ply"))


def write_npz(path, **arrays) -> Path:
    return atomic_write(path, lambda p: np.savez_compressed(open(p, "wb"), **arrays))


def write_transforms(path, camera_angle_x: float, file_paths: list[str], times: np.ndarray,
                     c2w: np.ndarray, **extra) -> Path:
    """D-NeRF/Blender transforms_*.json: camera_angle_x, frames[file_path, time, transform_matrix]."""
    times = np.asarray(times, dtype=np.float64)
    if len(file_paths) != len(times) or len(times) != len(c2w):
        raise ValueError(f"{path}: {len(file_paths)} paths, {len(times)} times, {len(c2w)} poses")
    if times.size and (times.min() < 0 or times.max() > 1):
        raise ValueError(f"{path}: times outside [0, 1]")
    frames = [{"file_path": fp, "time": float(t), "transform_matrix": m.tolist()}
              for fp, t, m in zip(file_paths, times, np.asarray(c2w, dtype=np.float64))]
    return write_json({"camera_angle_x": float(camera_angle_x), "frames": frames, **extra}, path)


def write_gif(frames: list[np.ndarray], path, fps: float = 12.0) -> Path:
    return atomic_write(path, lambda p: iio.imwrite(p, np.stack(frames), extension=".gif", duration=1000 / fps, loop=0))
