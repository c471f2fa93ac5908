"""Read a PartNet-Mobility-style folder (ours or a real one) into posable part meshes."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from .asset import MotionScript
from .kinematics import JointInfo, Kinematics
from .urdf import AssetError, check_partnet_folder, semantics


@dataclass
class ArticulatedObject:
    folder: Path
    kinematics: Kinematics
    part_links: list[str]  # links that carry geometry, in part-label order
    part_semantics: list[str]
    render_meshes: list[list[trimesh.Trimesh]]  # per part, meshes in the link frame (with visuals)
    gt_vertices: np.ndarray  # [V, 3] in link frames (see gt_labels)
    gt_faces: np.ndarray  # [F, 3] one shared face list
    gt_labels: np.ndarray  # [V] part index

    def part_poses(self, qpos: np.ndarray) -> np.ndarray:
        """Part-to-world poses [T, P, 4, 4]."""
        poses = self.kinematics.link_poses(qpos)
        index = [self.kinematics.link_names.index(name) for name in self.part_links]
        return poses[:, index]

    def posed_vertices(self, part_poses: np.ndarray) -> np.ndarray:
        """GT vertices [T, V, 3] in world coordinates for part poses [T, P, 4, 4]."""
        per_vertex = part_poses[:, self.gt_labels]  # [T, V, 4, 4]
        return np.einsum("tvij,vj->tvi", per_vertex[..., :3, :3], self.gt_vertices) + per_vertex[..., :3, 3]


def _load_meshes(path: Path) -> list[trimesh.Trimesh]:
    try:
        loaded = trimesh.load(path, process=False)
    except Exception as exc:  # trimesh raises many kinds on a broken file
        raise AssetError(f"{path}: cannot be read as a mesh ({exc})") from None
    meshes = loaded.dump() if isinstance(loaded, trimesh.Scene) else [loaded]
    meshes = [m for m in meshes if isinstance(m, trimesh.Trimesh) and len(m.faces)]
    if not meshes:
        raise AssetError(f"{path}: holds no triangles")
    return meshes


def load_articulated(folder: str | Path) -> ArticulatedObject:
    folder = Path(folder)
    urdf = check_partnet_folder(folder)
    kin = Kinematics(urdf)
    labels_by_link = semantics(folder)
    render: dict[str, list[trimesh.Trimesh]] = {}
    for vis in kin.visuals:
        for mesh in _load_meshes(Path(vis.filename)):
            mesh = mesh.copy()
            mesh.apply_scale(vis.scale) if np.allclose(vis.scale, vis.scale[0]) else mesh.apply_transform(np.diag([*vis.scale, 1.0]))
            mesh.apply_transform(vis.local_pose)
            render.setdefault(vis.link, []).append(mesh)
    part_links = [name for name in kin.link_names if name in render]
    pieces, labels = [], []
    for p, name in enumerate(part_links):
        # GT geometry without the duplicated per-face-colour vertices: merge coincident ones
        merged = trimesh.Trimesh(*_stack(render[name]), process=True)
        pieces.append(merged)
        labels.append(np.full(len(merged.vertices), p, dtype=np.int32))
    gt = trimesh.util.concatenate(pieces)
    return ArticulatedObject(folder, kin, part_links, [labels_by_link.get(n, n) for n in part_links],
                             [render[n] for n in part_links], np.asarray(gt.vertices, dtype=np.float64),
                             np.asarray(gt.faces, dtype=np.int64), np.concatenate(labels))


def _stack(meshes):
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    return (np.vstack([m.vertices for m in meshes]),
            np.vstack([m.faces + o for m, o in zip(meshes, offsets)]))


def default_motion(joints: list[JointInfo]) -> MotionScript:
    """Open each joint from its lower to its upper limit and back (continuous joints: one turn)."""
    keys = {}
    for j in joints:
        lo, hi = (0.0, 2 * np.pi) if j.type == "continuous" else (j.lower, j.upper)
        keys[j.name] = [(0.0, lo), (1.0, hi)] if j.type == "continuous" else [(0.0, lo), (0.5, hi), (1.0, lo + 0.2 * (hi - lo))]
    return MotionScript(keys)
