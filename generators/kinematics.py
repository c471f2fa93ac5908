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


def simulate_joint(urdf_path: str | Path, joint: str, seconds: float, dt: float = 1 / 240, frames: int = 60,
                   damping: float = 0.0, friction: float = 0.0, stiffness: float = 0.0, target: float = 0.0,
                   force: float = 0.0, force_seconds: float = 0.0, velocity: float = 0.0, mass: float = 1.0,
                   inertia: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """Drive one joint of a URDF with SAPIEN's PhysX (CPU, no gravity, no contacts): an initial
    joint velocity `velocity` (an impulse), a constant joint force `force` during the first
    `force_seconds`, a spring (`stiffness` towards `target`) and joint `damping` (PhysX's joint
    drive), and a Coulomb `friction` torque -friction sign(qdot) applied by us each step (PhysX's
    joint friction scales the joint's constraint force, which is zero without gravity or contacts).
    Every link gets `mass` and a diagonal `inertia` (the meshes carry none). Returns the times
    [frames] in [0, 1] and the joint value at them [frames] (sampled from `seconds` of simulation
    at step dt), to use as a motion."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import sapien
        from sapien.wrapper.urdf_loader import URDFLoader

    sapien.physx.set_scene_config(gravity=[0.0, 0.0, 0.0])
    scene = sapien.Scene([sapien.physx.PhysxCpuSystem()])
    scene.set_timestep(dt)
    loader = URDFLoader()
    loader.set_scene(scene)
    builder = loader.parse(str(urdf_path))[0][0]
    for lb in builder.link_builders:
        lb.visual_records.clear()
        lb.collision_records.clear()
        lb.set_mass_and_inertia(mass, sapien.Pose(), [inertia] * 3)
    art = builder.build()
    names = [j.name for j in art.active_joints]
    if joint not in names:
        raise ValueError(f"{urdf_path}: no joint {joint!r} (joints: {', '.join(names)})")
    index = names.index(joint)
    j = art.active_joints[index]
    j.set_drive_property(stiffness=stiffness, damping=damping)
    j.set_drive_target(target)
    qvel = np.zeros(art.dof, np.float32)
    qvel[index] = velocity
    art.set_qvel(qvel)
    steps = max(int(round(seconds / dt)), 1)
    record = np.empty(steps + 1)
    record[0] = float(art.qpos[index])
    for s in range(steps):
        qf = np.zeros(art.dof, np.float32)
        if s * dt < force_seconds:
            qf[index] += force
        v = float(art.qvel[index])
        if friction > 0:
            if abs(v) <= friction * dt / inertia:  # friction can stop it within this step: it sticks
                qvel = np.asarray(art.qvel, np.float32).copy()
                qvel[index] = 0.0
                art.set_qvel(qvel)
            else:
                qf[index] -= friction * np.sign(v)
        art.set_qf(qf)
        scene.step()
        record[s + 1] = float(art.qpos[index])
    record = np.unwrap(record)  # a continuous joint's position wraps
    times = np.linspace(0.0, 1.0, frames)
    return times, np.interp(times * steps, np.arange(steps + 1), record)
