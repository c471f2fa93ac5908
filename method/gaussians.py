"""3D Gaussians bound to primitive surfaces (D-Prism Sec. 3.1.2).

Each Gaussian sits at fixed barycentric coordinates on a face of its primitive's mesh. Its frame
comes from its three nearest fixed centres v1..v3 (chosen once, at initialisation) with centroid m:
r1 = normal of (v1, v2, v3), r2 = (v1 - m)/|.|, r3 = v2 - m orthogonalised against r1, r2;
scale S = diag(1e-8, dmax, dmax), dmax = max_k |v_k - g_c|. Opacity is the host primitive's; only
the SH colour is learned during main training. Refinement unfreezes barycentric logits (centres
stay on the surface), per-Gaussian log-scale and rotation offsets.
"""
from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree
from torch import nn
from torch.nn import functional as F

from .rotation import quaternion_to_matrix

TAU_S = 1e-8  # normal-direction scale: a thin surface
SH_C0 = 0.28209479177387814
SH_C1 = 0.4886025119029199
SH_C2 = (1.0925484305920792, -1.0925484305920792, 0.31539156525252005, -1.0925484305920792, 0.5462742152960396)
SH_C3 = (-0.5900435899266435, 2.890611442640554, -0.4570457994644658, 0.3731763325901154,
         -0.4570457994644658, 1.445305721320277, -0.5900435899266435)


def eval_sh(degree: int, sh: torch.Tensor, dirs: torch.Tensor) -> torch.Tensor:
    """Real spherical harmonics colour (3DGS's eval_sh). sh [N, (deg+1)^2, 3], dirs [N, 3] unit."""
    out = SH_C0 * sh[:, 0]
    if degree == 0:
        return out
    x, y, z = dirs[:, :1], dirs[:, 1:2], dirs[:, 2:]
    out = out - SH_C1 * y * sh[:, 1] + SH_C1 * z * sh[:, 2] - SH_C1 * x * sh[:, 3]
    if degree == 1:
        return out
    xx, yy, zz, xy, yz, xz = x * x, y * y, z * z, x * y, y * z, x * z
    out = (out + SH_C2[0] * xy * sh[:, 4] + SH_C2[1] * yz * sh[:, 5] + SH_C2[2] * (2 * zz - xx - yy) * sh[:, 6]
           + SH_C2[3] * xz * sh[:, 7] + SH_C2[4] * (xx - yy) * sh[:, 8])
    if degree == 2:
        return out
    return (out + SH_C3[0] * y * (3 * xx - yy) * sh[:, 9] + SH_C3[1] * xy * z * sh[:, 10]
            + SH_C3[2] * y * (4 * zz - xx - yy) * sh[:, 11] + SH_C3[3] * z * (2 * zz - 3 * xx - 3 * yy) * sh[:, 12]
            + SH_C3[4] * x * (4 * zz - xx - yy) * sh[:, 13] + SH_C3[5] * z * (xx - yy) * sh[:, 14]
            + SH_C3[6] * x * (xx - 3 * yy) * sh[:, 15])


def gaussian_frames(centres: torch.Tensor, neighbours: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Rotation [N, 3, 3] (columns r1, r2, r3) and dmax [N] from the neighbour centres.
    centres [N, 3]; neighbours [N, 3] indices into centres."""
    v = centres[neighbours]  # [N, 3 (v1..v3), 3]
    m = v.mean(1)
    r1 = F.normalize(torch.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0], dim=-1), dim=-1)
    r2 = F.normalize(v[:, 0] - m, dim=-1)
    u = v[:, 1] - m
    u = u - (u * r1).sum(-1, keepdim=True) * r1 - (u * r2).sum(-1, keepdim=True) * r2
    r3 = F.normalize(u, dim=-1)
    dmax = (v - centres[:, None]).norm(dim=-1).amax(1)
    return torch.stack([r1, r2, r3], -1), dmax


def nearest_centres(points: np.ndarray, primitive: np.ndarray) -> torch.Tensor:
    """Indices [N, 3] of each point's three nearest other points on the same primitive.
    points [N, 3]; primitive [N] the host primitive of each point."""
    out = np.zeros((len(primitive), 3), dtype=np.int64)
    for k in np.unique(primitive):
        sel = np.nonzero(primitive == k)[0]
        kk = min(4, len(sel))
        _, idx = cKDTree(points[sel]).query(points[sel], k=kk)
        idx = np.atleast_2d(idx).reshape(len(sel), kk)
        idx = np.pad(idx, ((0, 0), (0, 4 - kk)), mode="edge") if kk < 4 else idx
        out[sel] = sel[idx[:, 1:]]
    return torch.tensor(out)


class BoundGaussians(nn.Module):
    def __init__(self, faces: torch.Tensor, n_per_primitive: int, K: int, sh_degree: int,
                 rng: np.random.Generator, ico_vertices: torch.Tensor):
        super().__init__()
        self.sh_degree = sh_degree
        n_faces = faces.shape[0]
        prim = np.repeat(np.arange(K), n_per_primitive)
        face = rng.integers(0, n_faces, size=K * n_per_primitive)
        bary = rng.dirichlet(np.ones(3), size=K * n_per_primitive)
        self.register_buffer("primitive", torch.tensor(prim, dtype=torch.int64))
        self.register_buffer("face", torch.tensor(face, dtype=torch.int64))
        self.bary_logits = nn.Parameter(torch.tensor(np.log(bary), dtype=torch.float32))
        # neighbours: 3 nearest fixed centres on the same primitive, here on the unit icosphere
        # (refresh_neighbours finds them again on the primitives' current shapes)
        pts = np.einsum("nk,nkd->nd", bary, ico_vertices[faces[face]].numpy())
        self.register_buffer("neighbours", nearest_centres(pts, prim))
        n_sh = (sh_degree + 1) ** 2
        sh = torch.zeros(len(prim), n_sh, 3)
        sh[:, 0] = torch.tensor(rng.uniform(-0.5, 0.5, size=(len(prim), 3)), dtype=torch.float32)
        self.sh = nn.Parameter(sh)
        # refinement-only offsets (zero = the analytic frame and scale)
        self.log_scale_offset = nn.Parameter(torch.zeros(len(prim), 3))
        self.quat_offset = nn.Parameter(torch.tensor([[1.0, 0, 0, 0]]).repeat(len(prim), 1))

    def __len__(self) -> int:
        return self.primitive.shape[0]

    @torch.no_grad()
    def neighbours_on(self, prim_vertices: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
        """The three nearest fixed centres [N, 3] of each Gaussian on meshes prim_vertices [K, V, 3]."""
        pts = self.centres(prim_vertices, faces).cpu().numpy()
        return nearest_centres(pts, self.primitive.cpu().numpy()).to(self.primitive.device)

    @torch.no_grad()
    def sphere_neighbours(self, ico_vertices: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
        """The three nearest fixed centres [N, 3] on the unit icosphere."""
        bary = torch.softmax(self.bary_logits, -1).cpu().numpy()
        pts = np.einsum("nk,nkd->nd", bary, ico_vertices[faces[self.face]].cpu().numpy())
        return nearest_centres(pts, self.primitive.cpu().numpy()).to(self.primitive.device)

    def refresh_neighbours(self, prim_vertices: torch.Tensor, faces: torch.Tensor) -> None:
        """Find the neighbours again on the current shapes (prim_vertices [K, V, 3], any rigid pose).
        Sphere neighbours go bad as a primitive turns box-like: the superquadric mapping stretches
        the icosphere's polar and equatorial bands over the flat sides, and three sphere neighbours
        end up far apart or collinear, which gives huge or edge-on discs."""
        self.neighbours = self.neighbours_on(prim_vertices, faces)

    def centres(self, prim_vertices: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
        """Gaussian centres [N, 3] on the posed primitive meshes prim_vertices [K, V, 3]."""
        corners = prim_vertices[self.primitive[:, None], faces[self.face]]  # [N, 3, 3]
        bary = torch.softmax(self.bary_logits, -1)
        return (bary[..., None] * corners).sum(1)

    def covariances(self, centres: torch.Tensor, refine: bool) -> torch.Tensor:
        """Covariances [N, 3, 3] = R S^2 R^T from the neighbour frame (+ refinement offsets)."""
        R, dmax = gaussian_frames(centres, self.neighbours)
        scale = torch.stack([torch.full_like(dmax, TAU_S), dmax, dmax], -1)
        if refine:
            R = R @ quaternion_to_matrix(self.quat_offset)
            scale = scale * self.log_scale_offset.exp()
        return R @ torch.diag_embed(scale ** 2) @ R.transpose(1, 2)

    def colours(self, centres: torch.Tensor, cam_centre: torch.Tensor) -> torch.Tensor:
        dirs = F.normalize(centres - cam_centre[None], dim=-1)
        return (eval_sh(self.sh_degree, self.sh, dirs) + 0.5).clamp_min(0.0)
