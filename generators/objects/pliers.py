"""Pliers lying flat: two halves, each a jaw and a handle, rotating in opposite senses about the pivot."""
import numpy as np
import trimesh

from ..asset import Asset, Joint, Link, MotionScript, coloured, concat, cylinder

STEEL, GRIP_A, GRIP_B = (170, 175, 185), (200, 30, 40), (30, 80, 200)
T = 0.04  # thickness of one half


def bar(p0, p1, width, z, rgb, pattern=0.0) -> trimesh.Trimesh:
    """A flat bar from p0 to p1 (x, y) at height z."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    d = p1 - p0
    m = trimesh.creation.box(extents=[np.linalg.norm(d), width, T])
    m.apply_transform(trimesh.transformations.rotation_matrix(np.arctan2(d[1], d[0]), [0, 0, 1]))
    m.apply_translation([*(p0 + p1) / 2, z])
    return coloured(m, rgb, pattern=pattern, cell=0.03, max_edge=0.04)


def half(sign: int, z: float, grip) -> trimesh.Trimesh:
    jaw_tip, handle_end, handle_mid = (0.34, sign * 0.03), (-0.62, -sign * 0.1), (-0.22, -sign * 0.045)
    return concat([
        bar((0, sign * 0.012), jaw_tip, 0.05, z, STEEL, pattern=0.3),
        bar((0, 0), handle_mid, 0.06, z, STEEL),
        bar(handle_mid, handle_end, 0.075, z, grip, pattern=0.2),
        cylinder(0.055, T, [0, 0, z], [0, 0, 1], STEEL, sections=20),
    ])


def build() -> Asset:
    a = Joint("pivot_a", "revolute", "base", origin=[0, 0, 0], axis=[0, 0, 1], limit=(-0.1, 0.5))
    b = Joint("pivot_b", "revolute", "base", origin=[0, 0, 0], axis=[0, 0, -1], limit=(-0.1, 0.5))
    links = [Link("half_a", "handle_jaw", half(+1, T / 2, GRIP_A), a),
             Link("half_b", "handle_jaw", half(-1, 1.5 * T, GRIP_B), b)]
    script = [(0.0, 0.0), (0.25, 0.38), (0.5, 0.04), (0.75, 0.38), (1.0, 0.1)]
    motion = MotionScript({"pivot_a": script, "pivot_b": script})
    return Asset("pliers", links, motion)
