"""URDF kinematics with SAPIEN's PhysX (CPU) articulation: the only module that imports sapien.

SAPIEN needs a render device to build visual shapes, and CPU machines have none, so the visual
records are taken off the parsed link builders before building (collision shapes too: only poses
are needed). The mesh files and their local poses are kept and posed by the caller.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass
class VisualShape:
    link: str
    filename: str
    local_pose: np.ndarray  # [4, 4] mesh -> link frame
    scale: np.ndarray  # [3]


@dataclass
class JointInfo:
    name: str
    type: str  # revolute | continuous | prismatic
    lower: float
    upper: float
    child: str


class Kinematics:
    """An articulation loaded from a URDF: `link_poses(qpos)` gives link-to-world poses."""

    def __init__(self, urdf_path: str | Path):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "Failed to find system libvulkan": expected on CPU
            import sapien
            from sapien.wrapper.urdf_loader import URDFLoader

        self._scene = sapien.Scene([sapien.physx.PhysxCpuSystem()])
        loader = URDFLoader()
        loader.set_scene(self._scene)
        builders, actor_builders, _ = loader.parse(str(urdf_path))
        if len(builders) != 1 or actor_builders:
            raise ValueError(f"{urdf_path}: expected one articulation, found {len(builders)} (+{len(actor_builders)} loose bodies)")
        builder = builders[0]
        self.visuals: list[VisualShape] = []
        for lb in builder.link_builders:
            for rec in lb.visual_records:
                if rec.type != "file":
                    raise ValueError(f"{urdf_path}: link {lb.name} has a {rec.type!r} visual; only mesh files are supported")
                self.visuals.append(VisualShape(lb.name, rec.filename, rec.pose.to_transformation_matrix().astype(np.float64),
                                                np.asarray(rec.scale, dtype=np.float64)))
            lb.visual_records.clear()
            lb.collision_records.clear()
        self._art = builder.build()
        self.link_names = [link.name for link in self._art.links]
        self.joints = []
        for j in self._art.active_joints:
            lo, hi = np.asarray(j.get_limits(), dtype=np.float64).reshape(-1, 2)[0]
            jtype = "continuous" if not (np.isfinite(lo) and np.isfinite(hi)) else ("prismatic" if j.type.startswith("prismatic") else "revolute")
            self.joints.append(JointInfo(j.name, jtype, float(lo), float(hi), j.child_link.name))

    @property
    def joint_names(self) -> list[str]:
        return [j.name for j in self.joints]

    def link_poses(self, qpos: np.ndarray) -> np.ndarray:
        """Link-to-world poses [T, L, 4, 4] (float64) for joint positions qpos [T, dof]."""
        qpos = np.atleast_2d(np.asarray(qpos, dtype=np.float64))
        if qpos.shape[1] != len(self.joints):
            raise ValueError(f"qpos has {qpos.shape[1]} columns, articulation has {len(self.joints)} joints")
        out = np.empty((len(qpos), len(self.link_names), 4, 4))
        for t, q in enumerate(qpos):
            self._art.set_qpos(q.astype(np.float32))
            for i, link in enumerate(self._art.links):
                out[t, i] = link.entity_pose.to_transformation_matrix()
        return out
