"""From per-part rigid motion to an articulation: rigid groups, a static base, and one joint per
moving part (type, axis, a point on the axis, its value over time), plus the articulation metrics.
Plain numerics on arrays (numpy, scipy), usable for any method that gives rigid motions.

Conventions: poses are part-to-world [T, K, 4, 4]; a joint's motion is the child's pose relative to
the base at each time, taken from the canonical frame c: M(t) = (B(t)^-1 P(t)) (B(c)^-1 P(c))^-1,
so M(c) = I and the joint value is 0 at c (values are reported as offsets from the canonical time).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial.transform import Rotation

REVOLUTE_MIN_ANGLE = np.radians(2.0)  # below this largest rotation a joint is not revolute
PRISMATIC_MIN_TRAVEL = 0.01  # scene units: below this largest translation (and no rotation) it is fixed


@dataclass
class Joint:
    """One joint: type 'revolute' | 'prismatic' | 'fixed'; axis [3] unit (world, canonical time);
    origin [3] a point on the axis (revolute); values [T] angle (rad) or travel (units) from the
    canonical time, positive about / along `axis`; limits (min, max) of values; child: the member
    indices (primitives or parts) that move with it."""

    type: str
    axis: np.ndarray
    origin: np.ndarray
    values: np.ndarray
    child: list = field(default_factory=list)
    name: str = ""

    @property
    def limits(self) -> tuple[float, float]:
        return float(self.values.min()), float(self.values.max())


def relative_motion(poses: np.ndarray, i: int, j: int) -> np.ndarray:
    """inv(P_i(t)) P_j(t) [T, 4, 4]: member j's pose in member i's frame."""
    return np.linalg.inv(poses[:, i]) @ poses[:, j]


def rigid_groups(poses: np.ndarray, centres: np.ndarray, tol: float = 0.02) -> np.ndarray:
    """Group members whose relative motion is rigid over the sequence: i and j are linked when
    j's centre, carried in i's frame, moves less than `tol` scene units from its canonical
    position at every time (checked both ways). poses [T, K, 4, 4]; centres [K, 3] world points
    at t = 0 representative of each member (its centre). Returns labels [K] (connected components)."""
    T, K = poses.shape[:2]
    inv = np.linalg.inv(poses)  # [T, K, 4, 4]
    dev = np.zeros((K, K))
    # test points per member: its centre and three points 0.1 away (one point on a shared axis is not enough)
    for offset in np.vstack([np.zeros(3), 0.1 * np.eye(3)]):
        homog = np.c_[centres + offset, np.ones(K)]  # [K, 4]
        local0 = np.einsum("kij,lj->kli", inv[0], homog)  # point l in frame k at t = 0
        carried = np.einsum("tkij,klj->tkli", poses, local0)[..., :3]  # ... moved rigidly with member k
        actual = np.einsum("tlij,lj->tli", poses @ inv[:1], homog)[..., :3]  # ... moved with member l
        dev = np.maximum(dev, np.linalg.norm(carried - actual[:, None], axis=-1).max(0))  # [K, L]
    linked = (dev < tol) & (dev.T < tol)
    n, labels = connected_components(coo_matrix(linked.astype(np.int8)), directed=False)
    return labels


def base_group(poses: np.ndarray, labels: np.ndarray, weights: np.ndarray | None = None) -> int:
    """The group that moves least in the world (mean displacement of its members' origins over
    time, weighted by `weights` [K], e.g. volumes): the static base."""
    weights = np.ones(poses.shape[1]) if weights is None else np.asarray(weights, dtype=np.float64)
    disp = np.linalg.norm(poses[:, :, :3, 3] - poses[:1, :, :3, 3], axis=-1).mean(0)  # [K]
    groups = np.unique(labels)
    score = [np.average(disp[labels == g], weights=weights[labels == g]) for g in groups]
    return int(groups[int(np.argmin(score))])


def fit_joint(motion: np.ndarray) -> Joint:
    """Fit a joint to the relative motions M(t) [T, 4, 4] of a child in its base's frame (M = I at
    the canonical time). Revolute when the largest rotation exceeds REVOLUTE_MIN_ANGLE: the axis u is
    the principal direction of the rotation vectors (SVD of their stack, signed so that the first move
is positive), a point p on
    it minimises sum_t |(I - R_t) p - (t_t - (u . t_t) u)|^2 (scipy's least squares; unique up to
    sliding along u, and the least-norm solution is taken), values theta_t = the rotation angle about u.
    Prismatic when the rotation is below that and the translation exceeds PRISMATIC_MIN_TRAVEL: u is
    the principal direction of the translations, values d_t = u . t_t. Else fixed."""
    from scipy.linalg import lstsq

    R, t = motion[:, :3, :3], motion[:, :3, 3]
    rotvec = Rotation.from_matrix(R).as_rotvec()  # [T, 3]
    angles = np.linalg.norm(rotvec, axis=-1)
    if angles.max() > REVOLUTE_MIN_ANGLE:
        moved = rotvec[angles > 1e-6]
        axis = np.linalg.svd(moved, full_matrices=False)[2][0]
        if moved[0] @ axis < 0:  # positive about the axis at the first move (rotvecs flip past a half turn)
            axis = -axis
        A = np.concatenate([np.eye(3) - r for r in R])
        b = np.concatenate([ti - (axis @ ti) * axis for ti in t])
        origin = lstsq(A, b, lapack_driver="gelsd")[0]
        origin = origin - (origin @ axis) * axis  # the point of the axis nearest the world origin
        values = signed_angles(R, axis)
        return Joint("revolute", axis, origin, values)
    travel = np.linalg.norm(t, axis=-1)
    if travel.max() > PRISMATIC_MIN_TRAVEL:
        axis = np.linalg.svd(t, full_matrices=False)[2][0]
        if (t @ axis).sum() < 0:
            axis = -axis
        return Joint("prismatic", axis, np.zeros(3), t @ axis)
    return Joint("fixed", np.array([0.0, 0.0, 1.0]), np.zeros(3), np.zeros(len(motion)))


def signed_angles(R: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Unwrapped angle [T] of rotations R [T, 3, 3] about `axis`: atan2(vee(R - R^T) . axis / 2,
    (tr R - 1) / 2), exact for rotations about the axis, unwrapped over time (a full turn reads 2 pi)."""
    vee = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], -1)
    return np.unwrap(np.arctan2(vee @ axis / 2, (np.trace(R, axis1=1, axis2=2) - 1) / 2))


def articulate(poses: np.ndarray, centres: np.ndarray, canonical: int = 0, weights: np.ndarray | None = None,
               tol: float = 0.02) -> tuple[np.ndarray, int, list[Joint]]:
    """Groups, the base group and one joint per other group, from member poses [T, K, 4, 4]
    (primitives of a reconstruction, or GT parts). Each joint's motion is taken from the heaviest
    member of its group relative to the heaviest member of the base."""
    weights = np.ones(poses.shape[1]) if weights is None else np.asarray(weights, dtype=np.float64)
    labels = rigid_groups(poses, centres, tol)
    base = base_group(poses, labels, weights)
    rep = {g: int(np.nonzero(labels == g)[0][np.argmax(weights[labels == g])]) for g in np.unique(labels)}
    joints = []
    for g in np.unique(labels):
        if g == base:
            continue
        rel = relative_motion(poses, rep[base], rep[g])
        motion = rel @ np.linalg.inv(rel[canonical])[None]
        # in world coordinates at the canonical time: conjugate by the base's canonical pose
        B = poses[canonical, rep[base]]
        motion = B[None] @ motion @ np.linalg.inv(B)[None]
        joint = fit_joint(motion)
        joint.child = [int(k) for k in np.nonzero(labels == g)[0]]
        joints.append(joint)
    return labels, base, joints


# ----- metrics (PARIS, Liu et al. ICCV 2023, "Ang Err" / "Pos Err" / part motion; Real2Code's joint type) ---

def axis_angle_error_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two axis directions in degrees, sign-free: min(theta, 180 - theta) in [0, 90]."""
    c = abs(float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b))))
    return float(np.degrees(np.arccos(min(c, 1.0))))


def line_distance(p1: np.ndarray, u1: np.ndarray, p2: np.ndarray, u2: np.ndarray) -> float:
    """Distance between the lines p1 + s u1 and p2 + s u2 (scene units): |(p2 - p1) . (u1 x u2)| /
    |u1 x u2|, or the point-to-line distance when they are parallel."""
    u1, u2 = u1 / np.linalg.norm(u1), u2 / np.linalg.norm(u2)
    n = np.cross(u1, u2)
    d = p2 - p1
    if np.linalg.norm(n) < 1e-8:
        return float(np.linalg.norm(d - (d @ u1) * u1))
    return float(abs(d @ n) / np.linalg.norm(n))


def joint_state_error(pred: Joint, gt: Joint) -> float:
    """Mean over time of |q_pred(t) - q_gt(t)|, pred's values sign-flipped when its axis points the
    other way; degrees for revolute GT joints, scene units for prismatic ones."""
    sign = 1.0 if np.dot(pred.axis, gt.axis) >= 0 else -1.0
    err = np.abs(sign * pred.values - gt.values)
    return float(np.degrees(err.mean()) if gt.type == "revolute" else err.mean())
