"""A treasure chest whose domed lid opens about 180 degrees on a hinge along its back edge."""
import numpy as np
import trimesh

from ..asset import Asset, Joint, Link, MotionScript, box, coloured, concat

WOOD, GOLD, DARK = (120, 72, 35), (212, 170, 50), (50, 35, 20)
W, D, H = 1.0, 0.6, 0.42


def half_cylinder(radius, length, centre, sections=16) -> trimesh.Trimesh:
    """Half cylinder along x, flat side down, centred at `centre`."""
    ang = np.linspace(0, np.pi, sections + 1)
    ring = np.c_[np.cos(ang) * radius, np.sin(ang) * radius]  # (y, z) profile
    n = len(ring)
    verts = [np.c_[np.full(n, x), ring] for x in (-length / 2, length / 2)]
    verts = np.vstack(verts + [[[-length / 2, 0, 0], [length / 2, 0, 0]]])
    faces = []
    for a in range(n - 1):
        faces += [[a, a + 1, n + a + 1], [a, n + a + 1, n + a]]
        faces += [[2 * n, a + 1, a], [2 * n + 1, n + a, n + a + 1]]  # end caps as fans
    faces += [[0, n, 2 * n + 1], [0, 2 * n + 1, 2 * n], [n - 1, 2 * n, 2 * n + 1], [n - 1, 2 * n + 1, 2 * n - 1]]
    m = trimesh.Trimesh(verts, faces, process=False)
    m.fix_normals()
    m.apply_translation(centre)
    return m


def build() -> Asset:
    body = [box([W, D, H], [0, 0, H / 2], WOOD, pattern=0.25, cell=0.1, max_edge=0.1)]
    for x in (-0.3, 0.3):  # metal bands
        body.append(box([0.05, D + 0.02, H + 0.01], [x, 0, H / 2], GOLD))
    body.append(box([0.12, 0.02, 0.12], [0, -D / 2 - 0.01, H - 0.08], GOLD))  # lock plate
    body.append(box([0.03, 0.025, 0.05], [0, -D / 2 - 0.02, H - 0.09], DARK))  # keyhole

    lid = [box([W, D, 0.1], [0, 0, H + 0.05], WOOD, pattern=0.25, cell=0.1, max_edge=0.1),
           coloured(half_cylinder(D / 2, W, [0, 0, H + 0.1]), (140, 85, 40), pattern=0.3, cell=0.1, max_edge=0.1)]
    for x in (-0.3, 0.3):
        lid.append(coloured(half_cylinder(D / 2 + 0.012, 0.05, [x, 0, H + 0.1]), GOLD))
    lid.append(box([0.1, 0.02, 0.06], [0, -D / 2 - 0.01, H + 0.04], GOLD))  # clasp

    hinge = Joint("lid_hinge", "revolute", "base", origin=[0, D / 2, H], axis=[-1, 0, 0], limit=(0.0, np.pi))
    links = [Link("chest", "box_body", concat(body)), Link("lid", "lid", concat(lid), hinge)]
    motion = MotionScript({"lid_hinge": [(0.0, 0.0), (0.45, 3.05), (0.65, 3.05), (1.0, 0.3)]})
    return Asset("treasure_box", links, motion)
