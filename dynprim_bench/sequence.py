"""A dataset sequence on disk -> `Sequence`, validated on load.

Reads our Dynamic Primitive Dataset layout (see README) and, for general scenes, any D-NeRF /
Blender folder (transforms_{train,val,test}.json + PNGs, no GT meshes: rendering metrics only).
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import trimesh

from .errors import SequenceError
from .names import READABLE_SCHEMAS, REGIMES

SUPPORTED_SCHEMAS = set(READABLE_SCHEMAS)
TIME_TOL = 1e-6


@dataclass
class Split:
    """One split's cameras: OpenGL c2w [N, 4, 4], shared pinhole intrinsics [3, 3] (pixels), times [N]."""

    name: str
    root: Path
    file_paths: list[str]
    times: np.ndarray
    c2w: np.ndarray
    intrinsics: np.ndarray
    width: int
    height: int

    def __len__(self) -> int:
        return len(self.times)

    def image_path(self, i: int) -> Path:
        return self.root / (self.file_paths[i].removeprefix("./") + ".png")

    def rgba(self, i: int) -> np.ndarray:
        """Image i as float32 [H, W, 4] in [0, 1] (alpha = object mask)."""
        img = iio.imread(self.image_path(i))
        if img.ndim == 2:
            img = np.repeat(img[..., None], 3, axis=2)
        if img.shape[2] == 3:
            img = np.concatenate([img, np.full(img.shape[:2] + (1,), 255, img.dtype)], axis=2)
        return img.astype(np.float32) / np.float32(np.iinfo(img.dtype).max)

    def rgb_on(self, i: int, background: float = 1.0) -> np.ndarray:
        """Image i composited on a constant background, float32 [H, W, 3]."""
        rgba = self.rgba(i)
        return rgba[..., :3] * rgba[..., 3:] + background * (1 - rgba[..., 3:])


@dataclass
class Sequence:
    root: Path
    name: str
    meta: dict
    splits: dict[str, Split]
    times: np.ndarray  # [T] GT timestamps (= train times)
    gt_vertices: np.ndarray | None = None  # [T, V, 3]
    gt_faces: np.ndarray | None = None  # [F, 3]
    part_labels: np.ndarray | None = None  # [V]
    part_poses: np.ndarray | None = None  # [T, P, 4, 4]
    part_names: list[str] = field(default_factory=list)
    motion_range: np.ndarray | None = None  # [2, 3] min, max

    @property
    def has_gt(self) -> bool:
        return self.gt_vertices is not None

    @property
    def n_parts(self) -> int:
        return len(self.part_names)

    @property
    def regime(self) -> str:
        """The camera regime of the train views (names.REGIMES); schema-1.0 builds are all orbits;
        "unknown" for a folder without our meta.json (a general D-NeRF scene)."""
        if not self.meta:
            return "unknown"
        return self.meta.get("camera_path", {}).get("regime", "orbit")

    @property
    def emf(self) -> dict:
        """Effective multi-view factors from meta.json (omega, Omega), {} where not recorded."""
        return dict(self.meta.get("emf") or {})

    def time_index(self, t: float) -> int:
        """Index of GT timestamp t; raises if t is not one of them."""
        i = int(np.argmin(np.abs(self.times - t)))
        if abs(self.times[i] - t) > TIME_TOL:
            raise SequenceError(f"{self.root}: no GT at time {t}")
        return i

    @cached_property
    def gt_mesh0(self) -> trimesh.Trimesh:
        return trimesh.Trimesh(self.gt_vertices[0], self.gt_faces, process=False)


def _load_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise SequenceError(f"{path}: missing") from None
    except json.JSONDecodeError as exc:
        raise SequenceError(f"{path}: not valid JSON ({exc})") from None


def _load_split(root: Path, name: str, required: bool) -> Split | None:
    path = root / f"transforms_{name}.json"
    if not path.is_file():
        if required:
            raise SequenceError(f"{path}: missing")
        return None
    data = _load_json(path)
    frames = data.get("frames")
    if "camera_angle_x" not in data or not isinstance(frames, list):
        raise SequenceError(f"{path}: needs camera_angle_x and a frames list")
    paths, times, c2w = [], [], []
    for i, fr in enumerate(frames):
        try:
            paths.append(str(fr["file_path"]))
            c2w.append(np.asarray(fr["transform_matrix"], dtype=np.float64).reshape(4, 4))
        except (KeyError, ValueError) as exc:
            raise SequenceError(f"{path}: frame {i} lacks a valid file_path/transform_matrix ({exc})") from None
        t = float(fr.get("time", i / max(len(frames) - 1, 1)))
        if not (0.0 - TIME_TOL <= t <= 1.0 + TIME_TOL) or not np.isfinite(t):
            raise SequenceError(f"{path}: frame {i} ({paths[-1]}) has time {t} outside [0, 1]")
        times.append(t)
        img = root / (paths[-1].removeprefix("./") + ".png")
        if not img.is_file():
            raise SequenceError(f"{path}: frame {i} image {img} is missing")
    if not paths:
        if not required:
            return None  # an optional split built with 0 views (--val-views 0)
        raise SequenceError(f"{path}: no frames")
    first = root / (paths[0].removeprefix("./") + ".png")
    h, w = iio.improps(first).shape[:2]
    focal = 0.5 * w / np.tan(0.5 * float(data["camera_angle_x"]))
    K = np.array([[focal, 0, w / 2], [0, focal, h / 2], [0, 0, 1.0]])
    return Split(name, root, paths, np.array(times), np.stack(c2w), K, int(w), int(h))


def _check_time_order(path: Path, split: Split) -> None:
    """GT mesh i is train frame i, so the train frames must be listed in strictly increasing time:
    reversed, swapped or repeated times would pair every prediction with another frame's GT."""
    t = split.times
    bad = np.nonzero(np.diff(t) <= TIME_TOL)[0]
    if len(bad):
        i = int(bad[0]) + 1
        raise SequenceError(f"{path}: frame {i} ({split.file_paths[i]}) has time {t[i]:.6g}, not after frame {i - 1}'s "
                            f"{t[i - 1]:.6g}: train frames must be listed in strictly increasing time (GT mesh i is train frame i)")


def _load_gt(root: Path, n_times: int) -> tuple[np.ndarray, np.ndarray]:
    files = sorted((root / "gt").glob("mesh_*.ply"), key=lambda p: int(p.stem.split("_")[-1]))
    if len(files) != n_times:
        raise SequenceError(f"{root / 'gt'}: {len(files)} GT meshes for {n_times} train timestamps")
    verts, faces = [], None
    for i, f in enumerate(files):
        if int(f.stem.split("_")[-1]) != i:
            raise SequenceError(f"{f}: expected GT mesh index {i} (a frame is missing)")
        m = trimesh.load(f, process=False, force="mesh")
        if faces is None:
            faces = np.asarray(m.faces)
        elif m.faces.shape != faces.shape or not np.array_equal(m.faces, faces):
            raise SequenceError(f"{f}: faces differ from {files[0].name} (GT topology must be shared)")
        if verts and len(m.vertices) != len(verts[0]):
            raise SequenceError(f"{f}: {len(m.vertices)} vertices, {files[0].name} has {len(verts[0])}")
        verts.append(np.asarray(m.vertices, dtype=np.float64))
    return np.stack(verts), faces.astype(np.int64)


def dataset_fingerprint(root: str | Path) -> str:
    """sha256 (first 16 hex digits) of the sequence's meta.json (transforms_train.json for a
    general D-NeRF scene): which build a result was scored on."""
    root = Path(root)
    path = root / "meta.json" if (root / "meta.json").is_file() else root / "transforms_train.json"
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def load_sequence(root: str | Path) -> Sequence:
    """Load and validate a sequence folder; raises SequenceError naming the file and problem."""
    root = Path(root)
    if not root.is_dir():
        raise SequenceError(f"{root}: no such sequence folder (build it with python -m generators.build)")
    meta_path = root / "meta.json"
    meta = _load_json(meta_path) if meta_path.is_file() else {}
    if meta and meta.get("schema_version") not in SUPPORTED_SCHEMAS:
        raise SequenceError(f"{meta_path}: schema_version {meta.get('schema_version')!r} unknown "
                            f"(this version reads {sorted(SUPPORTED_SCHEMAS)})")
    regime = meta.get("camera_path", {}).get("regime") if meta else None
    if regime is not None and regime not in REGIMES:
        raise SequenceError(f"{meta_path}: camera_path.regime {regime!r} unknown ({', '.join(REGIMES)})")
    splits = {name: s for name in ("train", "val", "test")
              if (s := _load_split(root, name, required=name == "train")) is not None}
    seq = Sequence(root, meta.get("object", root.name), meta, splits, splits["train"].times)
    if not (root / "gt").is_dir():
        return seq  # a general D-NeRF scene: rendering metrics only
    _check_time_order(root / "transforms_train.json", splits["train"])
    seq.gt_vertices, seq.gt_faces = _load_gt(root, len(seq.times))
    parts_path = root / "gt" / "parts.npz"
    if parts_path.is_file():
        with np.load(parts_path) as parts:
            seq.part_labels = parts["part_labels"].astype(np.int64)
            seq.part_poses = parts["part_poses"]
            seq.part_names = [str(n) for n in parts["part_names"]]
        if len(seq.part_labels) != seq.gt_vertices.shape[1]:
            raise SequenceError(f"{parts_path}: {len(seq.part_labels)} part labels for {seq.gt_vertices.shape[1]} vertices")
    if "motion_range" in meta:
        seq.motion_range = np.array([meta["motion_range"]["min"], meta["motion_range"]["max"]])
    else:
        flat = seq.gt_vertices.reshape(-1, 3)
        seq.motion_range = np.stack([flat.min(0), flat.max(0)])
    return seq
