"""The asset description every generator stage shares: links with coloured meshes, joints, motion.

Conventions: world is Z-up, metres-free "scene units" (objects are normalised so that the largest
rest extent is 1 and the rest bounding box is centred at the origin). Every link frame has identity
rotation at rest and sits at its joint's pivot, so meshes are authored in rest world coordinates,
as PartNet-Mobility does.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.interpolate import PchipInterpolator

JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")


@dataclass
class Joint:
    """Joint of a link to its parent. `origin` is the pivot in rest world coordinates."""

    name: str
    type: str
    parent: str
    origin: np.ndarray  # [3]
    axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))  # [3]
    limit: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self):
        if self.type not in JOINT_TYPES:
            raise ValueError(f"joint {self.name}: unknown type {self.type!r}")
        self.origin = np.asarray(self.origin, dtype=np.float64)
        axis = np.asarray(self.axis, dtype=np.float64)
        self.axis = axis / np.linalg.norm(axis)


@dataclass
class Link:
    """A rigid part. `mesh` is in rest world coordinates with per-face colours (may be None)."""

    name: str
    semantic: str
    mesh: trimesh.Trimesh | None
    joint: Joint | None = None  # None: attached to the world base by a fixed joint


@dataclass
class MotionScript:
    """Per-joint keyframes (t in [0, 1], q) interpolated with a monotone cubic (PCHIP)."""

    keyframes: dict[str, list[tuple[float, float]]]

    def qpos(self, joint_names: list[str], times: np.ndarray) -> np.ndarray:
        """Joint positions [T, len(joint_names)]; joints without keyframes stay at 0."""
        times = np.asarray(times, dtype=np.float64)
        out = np.zeros((len(times), len(joint_names)))
        for j, name in enumerate(joint_names):
            keys = self.keyframes.get(name)
            if not keys:
                continue
            t, q = np.asarray(keys, dtype=np.float64).T
            out[:, j] = PchipInterpolator(t, q)(np.clip(times, t[0], t[-1])) if len(t) > 1 else q[0]
        return out


@dataclass
class Asset:
    name: str
    links: list[Link]
    motion: MotionScript

    @property
    def joints(self) -> list[Joint]:
        return [link.joint for link in self.links if link.joint is not None]

    def normalized(self) -> "Asset":
        """Scale to unit largest extent and centre the rest bounding box at the origin."""
        meshes = [link.mesh for link in self.links if link.mesh is not None]
        bounds = np.array([m.bounds for m in meshes])
        lo, hi = bounds[:, 0].min(0), bounds[:, 1].max(0)
        scale = 1.0 / float((hi - lo).max())
        centre = (lo + hi) / 2

        def move(p):
            return (np.asarray(p) - centre) * scale

        for link in self.links:
            if link.mesh is not None:
                link.mesh = link.mesh.copy()
                link.mesh.vertices = move(link.mesh.vertices)
            if link.joint is not None:
                link.joint.origin = move(link.joint.origin)
                if link.joint.type == "prismatic":
                    link.joint.limit = tuple(v * scale for v in link.joint.limit)
        return self


# ---------------------------------------------------------------------------------------------
# Mesh helpers used by the procedural objects.

def coloured(mesh: trimesh.Trimesh, rgb, pattern: float = 0.0, cell: float = 0.08,
             max_edge: float | None = None) -> trimesh.Trimesh:
    """Give `mesh` per-face colours: `rgb` (0-255) modulated by a 3D checker of size `cell`.

    The checker is what lets a photometric method see a part rotate about its own axis of
    symmetry; `max_edge` subdivides first so the pattern has faces to live on.
    """
    if max_edge is not None:
        v, f = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=max_edge)
        mesh = trimesh.Trimesh(v, f, process=False)
    centres = mesh.triangles_center
    checker = np.floor(centres / cell).astype(np.int64).sum(axis=1) % 2
    shade = 1.0 - pattern * checker[:, None]
    colours = np.clip(np.asarray(rgb, dtype=np.float64)[None] * shade, 0, 255).astype(np.uint8)
    mesh.visual = trimesh.visual.ColorVisuals(mesh, face_colors=np.c_[colours, np.full(len(colours), 255, np.uint8)])
    return mesh


def box(extents, centre, rgb, pattern=0.0, cell=0.08, max_edge=None) -> trimesh.Trimesh:
    m = trimesh.creation.box(extents=extents)
    m.apply_translation(centre)
    return coloured(m, rgb, pattern, cell, max_edge)


def cylinder(radius, height, centre, axis, rgb, sections=24, pattern=0.0, cell=0.08, max_edge=None):
    m = trimesh.creation.cylinder(radius=radius, height=height, sections=sections)
    m.apply_transform(trimesh.geometry.align_vectors([0, 0, 1], axis))
    m.apply_translation(centre)
    return coloured(m, rgb, pattern, cell, max_edge)


def concat(meshes: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    """Concatenate keeping per-face colours and every vertex (no merging, no reordering)."""
    return trimesh.util.concatenate(meshes)
