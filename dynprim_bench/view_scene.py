"""What the viewer shows, as plain arrays (no viser here, so it tests without a browser): the GT
parts as rigid meshes with per-frame poses, a D-Prism run's primitives the same way, any method's
mesh sequence, per-point tracking errors, and the cameras.

Rigid parts are sent to the browser once and then only moved (a pose per part per frame), so a
200-frame sequence costs one mesh upload per part plus 7 numbers per part per frame.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from .errors import BenchmarkError
from .names import mesh_index
from .sequence import Sequence

PALETTE = np.array([[231, 76, 60], [52, 152, 219], [46, 204, 113], [241, 196, 15], [155, 89, 182],
                    [230, 126, 34], [26, 188, 156], [236, 112, 160], [127, 140, 141], [52, 73, 94]], dtype=np.uint8)


def colour(i: int) -> tuple[int, int, int]:
    return tuple(int(c) for c in PALETTE[i % len(PALETTE)])


@dataclass
class RigidMeshes:
    """Meshes in their own frames and a pose per frame: world = poses[t, k] @ local."""

    names: list[str]
    vertices: list[np.ndarray]  # local [V_k, 3]
    faces: list[np.ndarray]  # [F_k, 3]
    poses: np.ndarray  # [T, K, 4, 4]
    colours: list[tuple[int, int, int]] = field(default_factory=list)

    def wxyz_position(self, t: int) -> tuple[np.ndarray, np.ndarray]:
        """Quaternions (w, x, y, z) [K, 4] and positions [K, 3] at frame t (viser's pose form)."""
        xyzw = Rotation.from_matrix(self.poses[t, :, :3, :3]).as_quat()
        return np.roll(xyzw, 1, axis=-1), self.poses[t, :, :3, 3]


def gt_parts(seq: Sequence) -> RigidMeshes:
    """The GT mesh split into its parts (a face belongs to the part of its first vertex), each in
    its part frame at frame 0, posed by gt/parts.npz's part_poses."""
    if seq.part_poses is None:
        raise BenchmarkError(f"{seq.root}: no gt/parts.npz, nothing to show per part")
    face_part = seq.part_labels[seq.gt_faces[:, 0]]
    names, verts, faces = [], [], []
    for p, name in enumerate(seq.part_names):
        sel = seq.gt_faces[face_part == p]
        used, inverse = np.unique(sel, return_inverse=True)
        inv0 = np.linalg.inv(seq.part_poses[0, p])
        verts.append(seq.gt_vertices[0, used] @ inv0[:3, :3].T + inv0[:3, 3])
        faces.append(inverse.reshape(-1, 3))
        names.append(name)
    return RigidMeshes(names, verts, faces, seq.part_poses, [colour(p) for p in range(len(names))])


def dprism_primitives(run_dir: Path) -> RigidMeshes:
    """A D-Prism run folder's primitives: primitives.json (per-frame R, T) and meshes/ (the union
    of the primitive meshes, primitive k's vertices in block k) split into one mesh per primitive."""
    run_dir = Path(run_dir)
    table_path = run_dir / "primitives.json"
    if not table_path.is_file():
        raise BenchmarkError(f"{table_path}: missing (train D-Prism first: python -m dynprim_bench.evaluate method=dprism ...)")
    table = json.loads(table_path.read_text())
    first = sorted((run_dir / "meshes").glob("mesh_*.ply"), key=lambda p: mesh_index(p.name) or 0)
    if not first:
        raise BenchmarkError(f"{run_dir / 'meshes'}: no mesh_*.ply")
    union = trimesh.load(first[0], process=False, force="mesh")
    k = int(table["n_primitives"])
    per = len(union.vertices) // k
    poses = np.zeros((len(table["frames"]), k, 4, 4))
    poses[..., 3, 3] = 1.0
    for t, frame in enumerate(table["frames"]):
        poses[t, :, :3, :3], poses[t, :, :3, 3] = np.asarray(frame["R"]), np.asarray(frame["T"])
    block_faces = union.faces[: len(union.faces) // k]
    verts = [(np.asarray(union.vertices[i * per:(i + 1) * per]) - poses[0, i, :3, 3]) @ poses[0, i, :3, :3]
             for i in range(k)]
    return RigidMeshes([f"primitive_{i}" for i in range(k)], verts, [block_faces] * k, poses,
                       [colour(i) for i in range(k)])


def mesh_sequence(folder: Path, n_frames: int) -> tuple[list[Path], int]:
    """The mesh_<i>.ply files of a consistent mesh sequence (frame order) and their count."""
    files = {mesh_index(p.name): p for p in Path(folder).glob("mesh_*.ply")}
    files.pop(None, None)
    if not files:
        raise BenchmarkError(f"{folder}: no mesh_<frame>.ply files")
    return [files[i] for i in sorted(files)][:n_frames], len(files)


def point_errors(path: Path, seq: Sequence, max_points: int = 20_000) -> tuple[np.ndarray, np.ndarray]:
    """GT sample positions [T, n, 3] and their tracking errors [T, n] from a per_point_errors.npz
    written by evaluate (tracking.save_errors=true); at most max_points, a fixed subsample."""
    from .metrics.tracking import points_on_mesh

    with np.load(path) as f:
        fi, bary, err = f["face_index"], f["barycentric"], f["errors"].astype(np.float32)
    if err.shape[0] != len(seq.times):
        raise BenchmarkError(f"{path}: errors for {err.shape[0]} frames, the sequence has {len(seq.times)}")
    keep = np.random.default_rng(0).permutation(len(fi))[:max_points]
    return points_on_mesh(seq.gt_vertices, seq.gt_faces, fi[keep], bary[keep]), err[:, keep]


def error_colours(errors: np.ndarray, vmax: float = 0.2) -> np.ndarray:
    """uint8 RGB [..., 3] of errors on matplotlib's turbo map, 0 (blue) to vmax scene units (red)."""
    from matplotlib import colormaps

    return (colormaps["turbo"](np.clip(errors / vmax, 0, 1))[..., :3] * 255).astype(np.uint8)


def camera_poses_cv(c2w_gl: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """OpenGL c2w [N, 4, 4] -> (wxyz [N, 4], positions [N, 3]) of OpenCV-convention cameras (x right,
    y down, looking along +z), the convention viser's frustums use."""
    R = c2w_gl[:, :3, :3] @ np.diag([1.0, -1.0, -1.0])
    return np.roll(Rotation.from_matrix(R).as_quat(), 1, axis=-1), c2w_gl[:, :3, 3]


def thumbnail(rgba: np.ndarray, side: int) -> np.ndarray:
    """uint8 RGB [side', side'', 3] on white from a float RGBA image in [0, 1]."""
    from PIL import Image

    rgb = rgba[..., :3] * rgba[..., 3:] + (1 - rgba[..., 3:])
    img = Image.fromarray((rgb * 255).round().astype(np.uint8))
    img.thumbnail((side, side))
    return np.asarray(img)
