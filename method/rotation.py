"""Rotation helpers: the 6D parametrisation (Zhou et al. 2019, pytorch3d's row convention),
quaternions and the SO(3) log angle."""
from __future__ import annotations

import torch
from torch.nn import functional as F


def rotation_6d_to_matrix(d6: torch.Tensor) -> torch.Tensor:
    """[..., 6] -> [..., 3, 3] by Gram-Schmidt on the two 3-vectors (they become rows 1 and 2)."""
    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = F.normalize(a1, dim=-1)
    b2 = F.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack((b1, b2, b3), dim=-2)


def matrix_to_rotation_6d(m: torch.Tensor) -> torch.Tensor:
    """[..., 3, 3] -> [..., 6]: the first two rows."""
    return m[..., :2, :].reshape(m.shape[:-2] + (6,))


def se3_exp(omega: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """The SE(3) exponential of twists (omega [..., 3] radians, v [..., 3]) -> [..., 4, 4]. A turn
    by theta about the unit axis a through the point p is the twist (theta a, theta p x a): both
    halves scale with the angle, so every point of a rigid part shares one twist (Nerfies' SE(3) field)."""
    wx, wy, wz = omega.unbind(-1)
    vx, vy, vz = v.unbind(-1)
    zero = torch.zeros_like(wx)
    xi = torch.stack([zero, -wz, wy, vx, wz, zero, -wx, vy, -wy, wx, zero, vz, zero, zero, zero, zero], -1)
    return torch.linalg.matrix_exp(xi.reshape(omega.shape[:-1] + (4, 4)))


def so3_angle(m: torch.Tensor) -> torch.Tensor:
    """Rotation angle |log_SO3(m)| in radians, [..., 3, 3] -> [...]; atan2 form, stable near 0."""
    skew = torch.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1)
    cos = (m.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2
    return torch.atan2((skew.pow(2).sum(-1) + 1e-12).sqrt() / 2, cos)


def quaternion_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """wxyz quaternions [..., 4] (normalised here) -> [..., 3, 3]."""
    w, x, y, z = F.normalize(q, dim=-1).unbind(-1)
    return torch.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1).reshape(q.shape[:-1] + (3, 3))

