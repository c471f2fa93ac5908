"""A folding chair: the seat folds up, the front legs swing back, the backrest tilts (three joints)."""
import numpy as np
import trimesh

from ..asset import Asset, Joint, Link, MotionScript, box, coloured, concat

METAL, SEAT, BACK = (90, 95, 105), (30, 120, 90), (200, 120, 40)
POST_Y, SEAT_Z = 0.18, 0.46


def strut(p0, p1, width, rgb) -> trimesh.Trimesh:
    """A square bar between two 3D points."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    m = trimesh.creation.box(extents=[width, width, np.linalg.norm(p1 - p0)])
    m.apply_transform(trimesh.geometry.align_vectors([0, 0, 1], p1 - p0))
    m.apply_translation((p0 + p1) / 2)
    return coloured(m, rgb, pattern=0.15, cell=0.05, max_edge=0.06)


def build() -> Asset:
    frame = [strut([sx * 0.22, POST_Y, 0], [sx * 0.22, POST_Y, 1.0], 0.035, METAL) for sx in (-1, 1)]
    frame.append(strut([-0.22, POST_Y, 0.06], [0.22, POST_Y, 0.06], 0.025, METAL))
    frame.append(strut([-0.22, POST_Y, 0.97], [0.22, POST_Y, 0.97], 0.025, METAL))

    seat = box([0.42, 0.42, 0.035], [0, POST_Y - 0.23, SEAT_Z], SEAT, pattern=0.25, cell=0.07, max_edge=0.06)
    legs = [strut([sx * 0.255, POST_Y, SEAT_Z - 0.02], [sx * 0.255, -0.3, 0.0], 0.03, (120, 125, 135)) for sx in (-1, 1)]
    legs.append(strut([-0.255, -0.26, 0.06], [0.255, -0.26, 0.06], 0.025, (120, 125, 135)))
    back = box([0.42, 0.03, 0.22], [0, POST_Y + 0.005, 0.84], BACK, pattern=0.25, cell=0.07, max_edge=0.06)

    seat_hinge = Joint("seat_hinge", "revolute", "base", origin=[0, POST_Y, SEAT_Z], axis=[-1, 0, 0], limit=(0, 1.5))
    leg_hinge = Joint("leg_hinge", "revolute", "base", origin=[0, POST_Y, SEAT_Z - 0.02], axis=[1, 0, 0], limit=(0, 0.8))
    back_hinge = Joint("back_hinge", "revolute", "base", origin=[0, POST_Y, 0.73], axis=[1, 0, 0], limit=(-0.1, 0.4))
    links = [Link("frame", "chair_frame", concat(frame)),
             Link("seat", "seat", seat, seat_hinge),
             Link("front_legs", "leg", concat(legs), leg_hinge),
             Link("backrest", "backrest", back, back_hinge)]
    motion = MotionScript({
        "seat_hinge": [(0.0, 0.0), (0.5, 1.45), (1.0, 0.2)],
        "leg_hinge": [(0.0, 0.0), (0.1, 0.0), (0.55, 0.7), (1.0, 0.1)],
        "back_hinge": [(0.0, 0.0), (0.3, 0.3), (0.7, 0.0), (1.0, 0.2)],
    })
    return Asset("folding_chair", links, motion)
