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
from scipy.spatial.transform import Rotation

REVOLUTE_MIN_ANGLE = np.radians(2.0)  # below this largest rotation a joint is not revolute
PRISMATIC_MIN_TRAVEL = 0.01  # scene units: below this largest translation (and no rotation) it is fixed
COLLINEAR = 0.1  # centres whose second principal spread is under this share of the first lie on a line
# Learned primitives: cut of the rigid-cluster tree (mean change of centre distances, scene units).
# 0.03 joined a chair's seat with two front-leg primitives (delta_0.10 0.904 -> 0.805); 0.01 left a
# tracked door's frame in 8 groups (docs/2026-12-20c-parts-from-centre-distances.md).
CENTRE_TOL = 0.02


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


def rigidity_deviation(poses: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """dev[k, l] = the largest distance over time between member l's test points moved with l's
    own motion and moved rigidly with member k (test points: its centre and three points 0.1 away,
    since one point on a shared axis would not see a turn about it). poses [T, K, 4, 4]; centres
    [K, 3] world points at t = 0. Symmetrised (max of both ways); 0 for members moving as one body."""
    T, K = poses.shape[:2]
    inv = np.linalg.inv(poses)
    dev = np.zeros((K, K))
    for offset in np.vstack([np.zeros(3), 0.1 * np.eye(3)]):
        homog = np.c_[centres + offset, np.ones(K)]  # [K, 4]
        local0 = np.einsum("kij,lj->kli", inv[0], homog)  # point l in frame k at t = 0
        carried = np.einsum("tkij,klj->tkli", poses, local0)[..., :3]  # ... moved rigidly with member k
        actual = np.einsum("tlij,lj->tli", poses @ inv[:1], homog)[..., :3]  # ... moved with member l
        dev = np.maximum(dev, np.linalg.norm(carried - actual[:, None], axis=-1).max(0))
    return np.maximum(dev, dev.T)


def distance_change(tracks: np.ndarray, canonical: int = 0) -> np.ndarray:
    """change[k, l] = mean over time of | |x_k(t) - x_l(t)| - |x_k(c) - x_l(c)| | for point tracks
    [T, K, 3] (scene units): 0 for points of one rigid body, whatever it does. Needs no
    orientations, which a learned primitive's images pin only loosely."""
    d = np.linalg.norm(tracks[:, :, None] - tracks[:, None], axis=-1)  # [T, K, K]
    return np.abs(d - d[canonical:canonical + 1]).mean(0)


def rigid_clusters(tracks: np.ndarray, canonical: int = 0, tol: float = CENTRE_TOL) -> np.ndarray:
    """Labels [K] (0, 1, ...) of members whose centre tracks [T, K, 3] keep their mutual distances:
    average-linkage clusters of distance_change cut at `tol` (scene units). Average linkage, not
    "any pair within tol": a member on a hinge's axis keeps its distance to both sides and would
    chain them into one group."""
    from scipy.cluster.hierarchy import fcluster, linkage
    from scipy.spatial.distance import squareform

    if tracks.shape[1] == 1:
        return np.zeros(1, dtype=np.int64)
    change = distance_change(tracks, canonical)
    return fcluster(linkage(squareform(change, checks=False), "average"), tol, "distance") - 1


def base_group(displacement: np.ndarray, labels: np.ndarray, weights: np.ndarray) -> int:
    """The group (labels [K]) whose members move least in the world: lowest mean of
    `displacement` [K] (each member's mean distance from its canonical position) weighted by
    `weights` [K], e.g. volumes. The static base."""
    groups = np.unique(labels)
    score = [np.average(displacement[labels == g], weights=weights[labels == g]) for g in groups]
    return int(groups[int(np.argmin(score))])


def fit_joint(motion: np.ndarray) -> Joint:
    """Fit a joint to the relative motions M(t) [T, 4, 4] of a child in its base's frame (M = I at
    the canonical time), or to several members' motions [M, T, 4, 4] at once (one part). Revolute when the largest rotation exceeds REVOLUTE_MIN_ANGLE: the axis u is
    the principal direction of the rotation vectors (SVD of their stack, signed so that the first move
is positive), a point p on
    it minimises sum_t |(I - R_t) p - (t_t - (u . t_t) u)|^2 (scipy's least squares; unique up to
    sliding along u, and the least-norm solution is taken), values theta_t = the rotation angle about u.
    Prismatic when the rotation is below that and the translation exceeds PRISMATIC_MIN_TRAVEL: u is
    the principal direction of the translations, values d_t = u . t_t. Else fixed."""
    from scipy.linalg import lstsq

    stack = motion.reshape(-1, 4, 4)  # several members' motions [M, T, 4, 4] fit as one joint
    T = motion.shape[-3]
    R, t = stack[:, :3, :3], stack[:, :3, 3]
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
        values = np.mean([signed_angles(Rm, axis) for Rm in R.reshape(-1, T, 3, 3)], axis=0)  # each member unwrapped
        return Joint("revolute", axis, origin, values)
    travel = np.linalg.norm(t, axis=-1)
    if travel.max() > PRISMATIC_MIN_TRAVEL:
        axis = np.linalg.svd(t, full_matrices=False)[2][0]
        if (t @ axis).sum() < 0:
            axis = -axis
        return Joint("prismatic", axis, np.zeros(3), (t @ axis).reshape(-1, T).mean(0))
    return Joint("fixed", np.array([0.0, 0.0, 1.0]), np.zeros(3), np.zeros(T))


def signed_angles(R: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Unwrapped angle [T] of rotations R [T, 3, 3] about `axis`: atan2(vee(R - R^T) . axis / 2,
    (tr R - 1) / 2), exact for rotations about the axis, unwrapped over time (a full turn reads 2 pi)."""
    vee = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], -1)
    return np.unwrap(np.arctan2(vee @ axis / 2, (np.trace(R, axis1=1, axis2=2) - 1) / 2))


def fit_point_joint(track: np.ndarray) -> Joint:
    """A joint from one point's trajectory [T, 3] (canonical first): a circle arc gives a revolute
    joint (axis = the normal of the arc's plane, the smallest principal direction of the track;
    origin = the circle's centre, least squares in that plane; values = the signed angle about the
    axis from the first point); a straight track a prismatic one; a still point a fixed one.
    For members whose rotations are unreliable (a learned primitive's orientation barely shows in
    its images) while their centres move right."""
    centred = track - track.mean(0)
    spread = np.linalg.svd(centred, full_matrices=False)
    sv, dirs = spread[1], spread[2]
    travel = np.linalg.norm(track - track[0], axis=-1).max()
    if travel < PRISMATIC_MIN_TRAVEL:
        return Joint("fixed", np.array([0.0, 0.0, 1.0]), np.zeros(3), np.zeros(len(track)))
    if sv[1] < 0.05 * sv[0]:  # a line
        axis = dirs[0] if (track[-1] - track[0]) @ dirs[0] >= 0 else -dirs[0]
        return Joint("prismatic", axis, np.zeros(3), (track - track[0]) @ axis)
    axis, u, v = dirs[2], dirs[0], dirs[1]
    xy = np.c_[centred @ u, centred @ v]
    # circle through the planar points: x^2 + y^2 = 2 a x + 2 b y + c (Kasa's algebraic fit)
    a, b, _ = np.linalg.lstsq(np.c_[2 * xy, np.ones(len(xy))], (xy ** 2).sum(1), rcond=None)[0]
    origin = track.mean(0) + a * u + b * v
    r0 = track[0] - origin
    angles = np.unwrap(np.arctan2(np.cross(r0, track - origin) @ axis, (track - origin) @ r0))
    if np.abs(angles).max() > 0 and angles[np.argmax(np.abs(angles))] < 0:
        axis, angles = -axis, -angles  # positive about the axis at the largest excursion
    origin = origin - (origin @ axis) * axis
    return Joint("revolute", axis, origin, angles)


def kabsch(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """4x4 rigid transform minimising sum |R src + t - dst|^2 (src, dst [N, 3], N >= 3)."""
    cs, cd = src.mean(0), dst.mean(0)
    U, _, Vt = np.linalg.svd((dst - cd).T @ (src - cs))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    M = np.eye(4)
    M[:3, :3] = U @ D @ Vt
    M[:3, 3] = cd - M[:3, :3] @ cs
    return M


def joint_distance(a: Joint, b: Joint) -> float:
    """How different two fitted joints are, in units of what we call the same joint: 15 degrees of
    axis direction, 0.1 scene units of axis line (revolute), 20 degrees (0.1 units) of mean value
    difference over time; another type is infinitely far. Learned primitives of one part agree to
    about this (a door leaf's primitives: axes within ~10 degrees, lines within ~0.05)."""
    if a.type != b.type:
        return np.inf
    if a.type == "fixed":
        return 0.0
    d = axis_angle_error_deg(a.axis, b.axis) / 15.0
    sign = 1.0 if a.axis @ b.axis >= 0 else -1.0
    values = np.abs(a.values - sign * b.values).mean()
    if a.type == "revolute":
        return d + line_distance(a.origin, a.axis, b.origin, b.axis) / 0.1 + np.degrees(values) / 20.0
    return d + values / 0.1


def articulate(poses: np.ndarray, centres: np.ndarray, canonical: int = 0, weights: np.ndarray | None = None,
               tol: float | None = None, use_rotations: bool = True) -> tuple[np.ndarray, int, list[Joint]]:
    """Parts and joints from member poses [T, K, 4, 4] (GT parts, or with use_rotations=False a
    reconstruction's primitives); centres [K, 3] world points at the canonical frame. Returns (labels
    [K], base label, joints with `child` = member indices); values run from the canonical frame.

    use_rotations=True (exact poses): 1. the base: the members moving rigidly (rigidity_deviation <
    tol) with the member that moves least in the world; 2. a joint fitted to each other member's
    motion relative to the base (fit_joint); 3. members whose joints are alike (joint_distance,
    average linkage, cut at 1) form one part, and one joint is fitted to all their motions together.

    use_rotations=False (learned primitives, whose orientations the images pin only loosely; see
    articulate_centres): the same from the members' centre tracks alone. `tol` defaults to 0.03
    with rotations, CENTRE_TOL without."""
    from scipy.cluster.hierarchy import fcluster, linkage
    from scipy.spatial.distance import squareform

    if not use_rotations:
        return articulate_centres(poses, centres, canonical, weights, CENTRE_TOL if tol is None else tol)
    tol = 0.03 if tol is None else tol
    K = poses.shape[1]
    weights = np.ones(K) if weights is None else np.asarray(weights, dtype=np.float64)
    disp = np.linalg.norm(poses[:, :, :3, 3] - poses[canonical:canonical + 1, :, :3, 3], axis=-1).mean(0)
    anchor = int(np.argmin(disp - 1e-9 * weights))
    in_base = rigidity_deviation(poses, centres)[anchor] < tol
    B = poses[:, anchor]
    rel = np.linalg.inv(B)[:, None] @ poses  # [T, K, 4, 4] each member in the base frame
    motion = rel @ np.linalg.inv(rel[canonical])[None]
    motion = B[canonical][None, None] @ motion @ np.linalg.inv(B[canonical])[None, None]  # world axes at c
    moving = np.nonzero(~in_base)[0]
    labels = np.zeros(K, dtype=np.int64)
    joints = []
    if len(moving):
        single = [fit_joint(motion[:, k]) for k in moving]
        if len(moving) > 1:
            d = np.minimum(np.array([[joint_distance(a, b) for b in single] for a in single]), 1e6)
            groups = fcluster(linkage(squareform(d, checks=False), "average"), 1.0, "distance")
        else:
            groups = np.ones(1, dtype=np.int64)
        for g in np.unique(groups):
            members = moving[groups == g]
            joint = fit_joint(np.moveaxis(motion[:, members], 1, 0))
            joint.child = [int(k) for k in members]
            joints.append(joint)
            labels[members] = len(joints)
    return labels, 0, joints


def articulate_centres(poses: np.ndarray, centres: np.ndarray, canonical: int = 0, weights: np.ndarray | None = None,
                       tol: float = CENTRE_TOL) -> tuple[np.ndarray, int, list[Joint]]:
    """articulate() for learned primitives, from their centre tracks x_k(t) = P_k(t) P_k(c)^-1 centres_k:
    1. rigid groups: rigid_clusters of the tracks (members keeping their mutual distances within
       `tol` on average over time);
    2. the base: base_group (the group whose members move least in the world, `weights` e.g.
       volumes); its motion per frame is the rigid fit (kabsch) of its members'
       tracks (with fewer than three members: its least-moving member's pose);
    3. a joint per other group, fitted to the per-frame rigid fit of its members' tracks in the
       base's frame (fit_joint; fewer than three members, or members on a line, as a thin temple's
       are: their fit_point_joint's averaged).
    Grouping by each primitive's own joint (fitted to one centre track) split a door's tracked
    frame into 17 groups: a primitive that barely moves gets a joint from its jitter."""
    T, K = poses.shape[:2]
    weights = np.ones(K) if weights is None else np.asarray(weights, dtype=np.float64)
    homog = np.c_[centres, np.ones(K)]
    world = np.einsum("tkij,kj->tki", poses @ np.linalg.inv(poses[canonical])[None], homog)[..., :3]  # [T, K, 3]
    groups = rigid_clusters(world, canonical, tol)
    disp = np.linalg.norm(world - world[canonical], axis=-1).mean(0)  # [K]
    base = base_group(disp, groups, weights)
    members = np.nonzero(groups == base)[0]
    if len(members) >= 3:
        B = np.stack([kabsch(world[canonical, members], world[t, members]) for t in range(T)])
    else:
        a = members[int(np.argmin(disp[members]))]
        B = poses[:, a] @ np.linalg.inv(poses[canonical, a])
    tracks = np.einsum("tij,tkj->tki", np.linalg.inv(B), np.concatenate([world, np.ones((T, K, 1))], -1))[..., :3]  # base frame

    labels = np.zeros(K, dtype=np.int64)
    joints = []
    for g in np.unique(groups):
        if g == base:
            continue
        ks = np.nonzero(groups == g)[0]
        if _rigid_fit_defined(tracks[canonical, ks]):
            joint = fit_joint(np.stack([kabsch(tracks[canonical, ks], tracks[t, ks]) for t in range(T)]))
        else:  # a turn about the line through collinear centres does not show in them
            joint = _average([fit_point_joint(tracks[:, k]) for k in ks])
        joint.child = [int(k) for k in ks]
        joints.append(joint)
        labels[ks] = len(joints)
    return labels, 0, joints


def _rigid_fit_defined(points: np.ndarray) -> bool:
    """Whether a rigid fit (kabsch) to points [N, 3] is pinned down: three or more that are not on
    a line (a turn about the line through collinear points does not show in them)."""
    if len(points) < 3:
        return False
    spread = np.linalg.svd(points - points.mean(0), compute_uv=False)
    return bool(spread[1] > COLLINEAR * spread[0])


def _average(joints: list[Joint]) -> Joint:
    ref = joints[0]
    signs = [1.0 if j.axis @ ref.axis >= 0 else -1.0 for j in joints]
    axis = np.mean([s * j.axis for s, j in zip(signs, joints)], 0)
    return Joint(ref.type, axis / np.linalg.norm(axis), np.mean([j.origin for j in joints], 0),
                 np.mean([s * j.values for s, j in zip(signs, joints)], 0))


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


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """|a & b| / |a | b| of two boolean masks (0 when both are empty)."""
    return float((a & b).sum() / max((a | b).sum(), 1))


def match_joint(gt_child: np.ndarray, gt_children: list, pred_children: list) -> tuple[int, float, bool] | None:
    """The predicted joint that stands for a GT joint, from boolean point masks: (index, IoU,
    swapped), or None when nothing overlaps. Direct: IoU of the two moving sides. Swapped: the
    prediction took the GT joint's moving part as its still base and moves the GT base instead (an
    object whose parts all move in the world, like pliers, has no preferred base); its IoU is
    min(IoU(pred base, GT child), IoU(pred child, GT base)), where a base is the points in no
    joint's child. The swapped joint's motion is the inverse: same axis line, values negated. The
    direct match wins ties."""
    if not pred_children:
        return None
    gt_base = ~np.any(gt_children, axis=0)
    pred_base = ~np.any(pred_children, axis=0)
    direct = [mask_iou(gt_child, p) for p in pred_children]
    swapped = [min(mask_iou(pred_base, gt_child), mask_iou(p, gt_base)) for p in pred_children]
    i, k = int(np.argmax(direct)), int(np.argmax(swapped))
    if swapped[k] > direct[i]:
        return k, swapped[k], True
    return (i, direct[i], False) if direct[i] > 0 else None


def joint_state_error(pred: Joint, gt: Joint) -> float:
    """Mean over time of |q_pred(t) - q_gt(t)|, pred's values sign-flipped when its axis points the
    other way; degrees for revolute GT joints, scene units for prismatic ones."""
    sign = 1.0 if np.dot(pred.axis, gt.axis) >= 0 else -1.0
    err = np.abs(sign * pred.values - gt.values)
    return float(np.degrees(err.mean()) if gt.type == "revolute" else err.mean())
