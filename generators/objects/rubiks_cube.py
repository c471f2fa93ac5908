"""A 3x3x3 Rubik's cube whose top layer turns a full 360 degrees about the vertical axis."""
import numpy as np

from ..asset import Asset, Joint, Link, MotionScript, box, concat

CUBIE, PITCH, STICKER = 0.30, 0.31, 0.25
FACE_COLOURS = {  # outward normal -> sticker colour (standard scheme)
    (1, 0, 0): (200, 20, 30), (-1, 0, 0): (255, 120, 0), (0, 1, 0): (0, 70, 200),
    (0, -1, 0): (0, 155, 70), (0, 0, 1): (245, 245, 245), (0, 0, -1): (255, 215, 0),
}


def cubie(i: int, j: int, k: int):
    centre = np.array([i, j, k], dtype=float) * PITCH
    parts = [box([CUBIE] * 3, centre, (25, 25, 25))]
    for normal, rgb in FACE_COLOURS.items():
        n = np.array(normal)
        if np.dot(n, [i, j, k]) != 1:  # only outward faces carry stickers
            continue
        size = np.where(n != 0, 0.006, STICKER)
        parts.append(box(size, centre + n * (CUBIE / 2 + 0.003), rgb))
    if (i, j, k) == (0, 0, 1):  # a logo off-centre on the top: the top face's turn is visible
        parts.append(box([0.08, 0.08, 0.004], centre + [0.06, 0.06, CUBIE / 2 + 0.008], (60, 60, 160)))
    return parts


def build() -> Asset:
    cells = [(i, j, k) for k in (-1, 0, 1) for j in (-1, 0, 1) for i in (-1, 0, 1)]
    lower = concat([p for c in cells if c[2] < 1 for p in cubie(*c)])
    top = concat([p for c in cells if c[2] == 1 for p in cubie(*c)])
    turn = Joint("top_turn", "continuous", "base", origin=[0, 0, 0], axis=[0, 0, 1])
    links = [Link("lower_layers", "cube_body", lower), Link("top_layer", "rotating_layer", top, turn)]
    two_pi = 2 * np.pi
    motion = MotionScript({"top_turn": [(0.0, 0.0), (0.1, 0.08), (0.5, np.pi), (0.9, two_pi - 0.08), (1.0, two_pi)]})
    return Asset("rubiks_cube", links, motion)
