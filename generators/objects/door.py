"""A door leaf swinging on a vertical hinge inside a fixed frame."""

from ..asset import Asset, Joint, Link, MotionScript, box, concat, cylinder

FRAME, LEAF, BRASS = (235, 230, 215), (150, 90, 50), (200, 160, 60)
HEIGHT, OPEN_W = 1.0, 0.54


def build() -> Asset:
    post = 0.06
    frame = [box([post, 0.1, HEIGHT], [sx * (OPEN_W / 2 + post / 2), 0, HEIGHT / 2], FRAME) for sx in (-1, 1)]
    frame.append(box([OPEN_W + 2 * post, 0.1, post], [0, 0, HEIGHT + post / 2], FRAME))
    frame.append(box([OPEN_W + 2 * post, 0.14, 0.02], [0, 0, 0.01], (90, 90, 90)))  # threshold

    x0, x1, z0, z1 = -OPEN_W / 2 + 0.005, OPEN_W / 2 - 0.005, 0.025, HEIGHT - 0.005
    leaf = [box([x1 - x0, 0.04, z1 - z0], [(x0 + x1) / 2, 0, (z0 + z1) / 2], LEAF, pattern=0.2, cell=0.09, max_edge=0.06)]
    for sy in (-1, 1):  # raised panels on both faces and a lever handle
        for zc in (0.3, 0.72):
            leaf.append(box([0.36, 0.01, 0.3], [0, sy * 0.025, zc], (120, 70, 40), pattern=0.15, cell=0.05, max_edge=0.08))
        leaf.append(cylinder(0.018, 0.04, [0.19, sy * 0.04, 0.5], [0, 1, 0], BRASS, sections=12))
        leaf.append(box([0.1, 0.02, 0.02], [0.15, sy * 0.065, 0.5], BRASS))
    hinge = Joint("door_hinge", "revolute", "base", origin=[x0, 0, 0], axis=[0, 0, 1], limit=(0.0, 1.9))
    links = [Link("frame", "door_frame", concat(frame)), Link("leaf", "door_leaf", concat(leaf), hinge)]
    motion = MotionScript({"door_hinge": [(0.0, 0.0), (0.5, 1.75), (1.0, 0.3)]})
    return Asset("door", links, motion)
