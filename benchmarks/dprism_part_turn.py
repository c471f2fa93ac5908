"""How far do a moving part's primitives turn, against the part's GT turn? A diagnostic that reads GT.

The primitives that carry a moving part (more than --share of their Gaussians nearest that part's
GT surface at t = 0, as benchmarks/dprism_gt_motion_loss.py labels them) are followed over the
sequence. Every --every-th frame prints the part's GT turn about its joint axis and, as the median
over its carriers, how far the learned centres orbit that axis and how far the primitives turn
about it themselves (degrees, unwrapped over time). A part that is followed shows all three equal;
a part whose carriers orbit without turning, or orbit back as the GT turn passes a symmetry of the
part, shows where its motion is lost.

    python benchmarks/dprism_part_turn.py --data data/rubiks_cube --run runs/dprism/rubiks_cube
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def joint_axis(rel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(unit axis [3], a point on it [3]) of a part's motion rel [T, 4, 4] (from t = 0), read at the
    first frame it has turned 30 degrees (or half its largest turn), so that the axis points the way
    it starts to turn (a later 250-degree turn reads as 110 about the opposite axis): the rotation
    vector's direction, and p with (I - R) p = d (least squares)."""
    angles = np.linalg.norm(Rotation.from_matrix(rel[:, :3, :3]).as_rotvec(), axis=-1)
    i = int(np.argmax(angles >= min(np.radians(30), angles.max() / 2)))
    R, d = rel[i, :3, :3], rel[i, :3, 3]
    rotvec = Rotation.from_matrix(R).as_rotvec()
    axis = rotvec / max(np.linalg.norm(rotvec), 1e-12)
    pivot = np.linalg.lstsq(np.eye(3) - R, d, rcond=None)[0]
    return axis, pivot


def turn_about(R: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Signed turns [T] (degrees, unwrapped) of rotations R [T, 3, 3] about a unit axis: the
    rotation vector's component along it."""
    return np.degrees(np.unwrap(Rotation.from_matrix(R).as_rotvec() @ axis))


def orbit_about(points: np.ndarray, axis: np.ndarray, pivot: np.ndarray) -> np.ndarray:
    """Signed angles [T] (degrees, unwrapped) by which points [T, 3] have moved about the axis
    through pivot since the first: atan2(axis . (u_0 x u_t), u_0 . u_t), u projected off the axis."""
    u = points - pivot
    u = u - (u @ axis)[:, None] * axis
    return np.degrees(np.unwrap(np.arctan2(np.cross(u[0], u) @ axis, u @ u[0])))


def main() -> None:
    from dprism_gt_motion_loss import carrier_parser, carriers, load_trained

    args = carrier_parser(__doc__.split("\n\n")[0], every=20).parse_args()
    import torch

    from method.rotation import rotation_6d_to_matrix

    seq, trainer = load_trained(args)
    model = trainer.model.eval()
    rel = seq.part_poses @ np.linalg.inv(seq.part_poses[0])[None]
    carrier, moving = carriers(seq, model, args.share, rel)
    with torch.no_grad():
        poses = [model.pose(float(t)) for t in seq.times]
    T = np.stack([q.T.numpy() for q in poses])  # [T, K, 3]
    R = np.stack([rotation_6d_to_matrix(q.rot6d).numpy() for q in poses])  # [T, K, 3, 3]
    for q in moving:
        ks = np.nonzero(carrier == q)[0]
        axis, pivot = joint_axis(rel[:, q])
        gt = turn_about(rel[:, q, :3, :3], axis)
        print(f"{seq.part_names[q]}: axis {np.round(axis, 3).tolist()}, carriers {ks.tolist()}")
        if len(ks) == 0:
            continue
        orbit = np.median([orbit_about(T[:, k], axis, pivot) for k in ks], axis=0)
        turn = np.median([turn_about(R[:, k] @ R[0, k].T, axis) for k in ks], axis=0)
        print("t | GT turn | carriers' centres orbit (median) | carriers turn (median), degrees")
        for i in range(0, len(seq.times), args.every):
            print(f"{seq.times[i]:.3f} | {gt[i]:.0f} | {orbit[i]:.0f} | {turn[i]:.0f}")


if __name__ == "__main__":
    main()
