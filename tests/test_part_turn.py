"""The turn and orbit angles of benchmarks/dprism_part_turn.py on a hand-made hinge."""
import sys
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from dprism_part_turn import joint_axis, orbit_about, turn_about  # noqa: E402

PIVOT = np.array([1.0, 2.0, 0.0])
DEGREES = np.array([0.0, 40.0, 100.0, 170.0, 250.0, 355.0])  # past 180: the angles must unwrap


def hinge(degrees: np.ndarray) -> np.ndarray:
    """[T, 4, 4] rotations about +z through PIVOT."""
    rel = np.tile(np.eye(4), (len(degrees), 1, 1))
    rel[:, :3, :3] = Rotation.from_euler("z", degrees[:, None], degrees=True).as_matrix()
    rel[:, :3, 3] = PIVOT - rel[:, :3, :3] @ PIVOT
    return rel


def test_joint_axis_turn_and_orbit_recover_a_hinge_turning_past_180_degrees():
    rel = hinge(DEGREES)
    axis, pivot = joint_axis(rel)
    assert np.allclose(axis, [0, 0, 1], atol=1e-9)
    assert np.allclose(pivot[:2], PIVOT[:2], atol=1e-9)  # along the axis the point is free
    assert np.allclose(turn_about(rel[:, :3, :3], axis), DEGREES, atol=1e-6)
    point = np.array([3.0, 2.0, 0.7])  # 2 from the axis, 0.7 above the pivot
    moved = rel[:, :3, :3] @ point + rel[:, :3, 3]
    assert np.allclose(orbit_about(moved, axis, pivot), DEGREES, atol=1e-6)
    assert np.allclose(orbit_about(np.tile(point, (6, 1)), axis, pivot), 0.0)  # a still point does not orbit
    assert np.allclose(turn_about(rel[:, :3, :3], -axis), -DEGREES, atol=1e-6)  # the sign follows the axis
