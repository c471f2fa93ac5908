"""Superquadric primitives made from a unit icosphere (D-Prism Sec. 3.1.1, as DBW)."""
from __future__ import annotations

import math

import numpy as np
import torch
import trimesh
from torch import nn

from .rotation import rotation_6d_to_matrix

E_MIN, E_MAX = 0.1, 1.9  # DBW bounds the shape exponents with a sigmoid
EPS = 1e-6


def icosphere(level: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Unit icosphere vertices [V, 3] (float32) and faces [F, 3] (int64), from trimesh."""
    m = trimesh.creation.icosphere(subdivisions=level)
    return torch.tensor(m.vertices, dtype=torch.float32), torch.tensor(m.faces, dtype=torch.int64)


def sphere_angles(v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """eta = asin(v_y) in [-pi/2, pi/2], omega = atan2(v_x, v_z) in [-pi, pi] (DBW's convention)."""
    return torch.asin(v[..., 1].clamp(-1, 1)), torch.atan2(v[..., 0], v[..., 2])


def signed_pow(x: torch.Tensor, e: torch.Tensor) -> torch.Tensor:
    """sign(x) |x|^e, with |x| floored so the gradient stays finite at 0."""
    return torch.sign(x) * x.abs().clamp_min(EPS) ** e


def superquadric_points(eta: torch.Tensor, omega: torch.Tensor, e: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    """F(eta, omega) = (s1 c^e1(eta) c^e2(omega), s2 s^e1(eta), s3 c^e1(eta) s^e2(omega)).
    eta, omega [V]; e [K, 2]; s [K, 3] -> local points [K, V, 3]."""
    e1, e2 = e[:, :1], e[:, 1:]
    ce, se = torch.cos(eta)[None], torch.sin(eta)[None]
    cw, sw = torch.cos(omega)[None], torch.sin(omega)[None]
    c1 = signed_pow(ce, e1)
    x = c1 * signed_pow(cw, e2)
    y = signed_pow(se, e1)
    z = c1 * signed_pow(sw, e2)
    return torch.stack([x, y, z], -1) * s[:, None, :]


def inside_outside(x_local: torch.Tensor, e: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    """Superquadric inside-outside function f (< 1 inside, = 1 on the surface) for the mapping
    above: f = ((|x/s1|^(2/e2) + |z/s3|^(2/e2))^(e2/e1) + |y/s2|^(2/e1)). x_local [K, N, 3]."""
    e1, e2 = e[:, None, 0], e[:, None, 1]
    q = (x_local / s[:, None, :]).abs().clamp_min(EPS)
    return (q[..., 0] ** (2 / e2) + q[..., 2] ** (2 / e2)) ** (e2 / e1) + q[..., 1] ** (2 / e1)




def log_inside_outside(x_local: torch.Tensor, e: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    """log f of inside_outside, computed in log space (log-sum-exp): finite, with a finite
    gradient, where f's terms overflow or underflow float32."""
    e1, e2 = e[:, None, 0], e[:, None, 1]
    lq = (x_local / s[:, None, :]).abs().clamp_min(EPS).log()
    lxz = torch.logaddexp(lq[..., 0] * (2 / e2), lq[..., 2] * (2 / e2))
    return torch.logaddexp(lxz * (e2 / e1), lq[..., 1] * (2 / e1))


def radial_sdf(x_local: torch.Tensor, e: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    """Radial Euclidean distance approximation of the signed distance (negative inside):
    |x| (1 - f^(-e1/2)) (Jaklic et al.); x_local [K, N, 3] -> [K, N]. f^(-e1/2) is taken as
    exp(-e1/2 log f) with log f from log_inside_outside: the plain formula to float rounding where
    f's float32 terms are moderate, and finite, with a finite gradient, where they (or their
    derivatives, b^p log b) leave float32: a far point of a thin, box-like primitive, or a point
    near a primitive's y axis where xz^(e2/e1) with e2 < e1 is taken at an xz that underflows."""
    e1 = e[:, None, 0]
    return x_local.norm(dim=-1) * (1 - torch.exp(-e1 / 2 * log_inside_outside(x_local, e, s).clamp_min(math.log(EPS))))


def log_beta(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return torch.lgamma(a) + torch.lgamma(b) - torch.lgamma(a + b)


def superquadric_volume(e: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    """V = 2 s1 s2 s3 e1 e2 B(e1/2 + 1, e1) B(e2/2, e2/2) (Barr's closed form; the paper prints an
    equivalent Gamma/Beta form). e [K, 2], s [K, 3] -> [K]."""
    e1, e2 = e[:, 0], e[:, 1]
    return 2 * s.prod(-1) * e1 * e2 * torch.exp(log_beta(e1 / 2 + 1, e1) + log_beta(e2 / 2, e2 / 2))


class Primitives(nn.Module):
    """K superquadrics: shape e1, e2 (sigmoid-bounded), scales s1..s3, 6D rotation R,
    translation T (canonical space) and opacity alpha (sigmoid). x_world = rot(R) x + T.

    As in DBW, the world scale is s_scene * exp(log_scale): the learnable scale stays O(1) and
    s_scene sets the initial size (the paper's per-object s_scene)."""

    def __init__(self, T: torch.Tensor, scale: torch.Tensor, rot6d: torch.Tensor, e: torch.Tensor,
                 opacity: torch.Tensor, ico_level: int = 1, s_scene: float = 1.0):
        super().__init__()
        self.register_buffer("s_scene", torch.tensor(float(s_scene)))
        self.T = nn.Parameter(T.float())
        self.log_scale = nn.Parameter((scale.float() / s_scene).log())
        self.rot6d = nn.Parameter(rot6d.float())
        self.e_raw = nn.Parameter(torch.logit((e.float() - E_MIN) / (E_MAX - E_MIN)))
        self.opacity_raw = nn.Parameter(torch.logit(opacity.float().clamp(1e-4, 1 - 1e-4)))
        verts, faces = icosphere(ico_level)
        self.register_buffer("ico_vertices", verts)
        self.register_buffer("faces", faces)
        eta, omega = sphere_angles(verts)
        self.register_buffer("eta", eta)
        self.register_buffer("omega", omega)

    @classmethod
    def random_init(cls, K: int, motion_range: np.ndarray, s_scene: float, rng: np.random.Generator,
                    ico_level: int = 1) -> "Primitives":
        """T uniform in the motion range; scales s_scene * U(0.5, 1.5); random rotation; e ~ U(0.5, 1.5)."""
        lo, hi = np.asarray(motion_range, dtype=np.float64)
        T = rng.uniform(lo, hi, size=(K, 3))
        scale = s_scene * rng.uniform(0.5, 1.5, size=(K, 3))
        rot = torch.tensor(rng.normal(size=(K, 6)))
        e = rng.uniform(0.5, 1.5, size=(K, 2))
        return cls(torch.tensor(T), torch.tensor(scale), rot, torch.tensor(e), torch.full((K,), 0.9), ico_level, s_scene)

    @property
    def n_primitives(self) -> int:
        return self.T.shape[0]

    @property
    def e(self) -> torch.Tensor:
        return E_MIN + (E_MAX - E_MIN) * torch.sigmoid(self.e_raw)

    @property
    def scale(self) -> torch.Tensor:
        return self.s_scene * self.log_scale.exp()

    @property
    def opacity(self) -> torch.Tensor:
        return torch.sigmoid(self.opacity_raw)

    def local_vertices(self) -> torch.Tensor:
        """Superquadric vertices in each primitive's frame, [K, V, 3]."""
        return superquadric_points(self.eta, self.omega, self.e, self.scale)

    def volume(self) -> torch.Tensor:
        """World volume [K]."""
        return superquadric_volume(self.e, self.scale)

    def unit_volume(self) -> torch.Tensor:
        """Volume of the learnable (s_scene-free) superquadric, the V of L_vol."""
        return superquadric_volume(self.e, self.log_scale.exp())

    def world_vertices(self, T: torch.Tensor, rot6d: torch.Tensor) -> torch.Tensor:
        """Vertices [K, V, 3] posed by translation T [K, 3] and 6D rotation rot6d [K, 6]."""
        R = rotation_6d_to_matrix(rot6d)
        return torch.einsum("kij,kvj->kvi", R, self.local_vertices()) + T[:, None, :]
