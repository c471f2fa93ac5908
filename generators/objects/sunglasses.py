"""Sunglasses standing upright: a fixed front frame and two temples folding on their hinges."""
import trimesh

from ..asset import Asset, Joint, Link, MotionScript, box, coloured, concat, cylinder

RIM, LENS, TEMPLE = (30, 30, 35), (40, 70, 110), (150, 90, 40)
LENS_R, LENS_X, HINGE_X = 0.19, 0.25, 0.49


def rim(x: float) -> trimesh.Trimesh:
    m = trimesh.creation.annulus(r_min=LENS_R, r_max=LENS_R + 0.03, height=0.03, sections=32)
    m.apply_transform(trimesh.geometry.align_vectors([0, 0, 1], [0, 1, 0]))
    m.apply_translation([x, 0, 0])
    return coloured(m, RIM)


def temple(side: int) -> trimesh.Trimesh:
    x = side * HINGE_X
    arm = box([0.025, 0.78, 0.04], [x, 0.41, 0.06], TEMPLE, pattern=0.35, cell=0.04, max_edge=0.05)
    tip = trimesh.creation.box(extents=[0.025, 0.16, 0.035])
    tip.apply_transform(trimesh.transformations.rotation_matrix(-0.6, [1, 0, 0]))
    tip.apply_translation([x, 0.84, 0.0])
    return concat([arm, coloured(tip, TEMPLE, pattern=0.35, cell=0.04, max_edge=0.05)])


def build() -> Asset:
    front = [rim(-LENS_X), rim(LENS_X),
             cylinder(LENS_R, 0.012, [-LENS_X, 0, 0], [0, 1, 0], LENS, sections=32, pattern=0.3, cell=0.06, max_edge=0.05),
             cylinder(LENS_R, 0.012, [LENS_X, 0, 0], [0, 1, 0], (60, 90, 120), sections=32, pattern=0.3, cell=0.06, max_edge=0.05),
             box([0.1, 0.03, 0.03], [0, 0, 0.09], RIM)]  # bridge
    for side in (-1, 1):  # end pieces carrying the hinges
        front.append(box([0.06, 0.05, 0.06], [side * (HINGE_X - 0.02), 0.0, 0.06], RIM))
    left = Joint("hinge_left", "revolute", "base", origin=[-HINGE_X, 0.02, 0.06], axis=[0, 0, -1], limit=(0, 1.6))
    right = Joint("hinge_right", "revolute", "base", origin=[HINGE_X, 0.02, 0.06], axis=[0, 0, 1], limit=(0, 1.6))
    links = [Link("front", "frame", concat(front)),
             Link("temple_left", "temple", temple(-1), left),
             Link("temple_right", "temple", temple(1), right)]
    motion = MotionScript({
        "hinge_right": [(0.0, 0.0), (0.5, 1.45), (1.0, 0.1)],
        "hinge_left": [(0.0, 0.0), (0.15, 0.0), (0.65, 1.45), (1.0, 0.3)],
    })
    return Asset("sunglasses", links, motion)
