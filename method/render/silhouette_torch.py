"""Soft silhouette of the primitive meshes (DBW / SoftRas style) in pure PyTorch, for L_mask.

Per pixel p and primitive j: d_j(p) = min over j's faces of the signed 2D distance from p to the
projected triangle (negative inside), a_j = exp(-max(d_j, 0) / sigma) * alpha_j, and
mask = 1 - prod_j (1 - a_j). Taking the distance to each primitive's silhouette (rather than
multiplying one factor per face, as SoftRas does with a far smaller sigma) keeps a primitive made of
hundreds of faces from inflating the mask. Faces with a vertex behind the near plane are dropped.
`soft_silhouette` bins faces into tiles (a face is kept for a tile when its box, grown by the
distance where a_j < 1e-4, touches it); `soft_silhouette_brute_force` evaluates every face at
every pixel. They agree to ~1e-4.
"""
from __future__ import annotations

import math

import torch

from .camera import Camera

CUTOFF = math.log(1e4)  # a_k < 1e-4 beyond CUTOFF * sigma


def _project_faces(vertices: torch.Tensor, faces: torch.Tensor, face_group: torch.Tensor, cam: Camera):
    """(projected triangles [F', 3, 2], their group [F'], their vertex indices [F', 3]): the faces
    with no vertex behind the near plane."""
    x = cam.to_camera(vertices)
    uv = cam.project(x)
    ok = (x.detach()[faces][..., 2] > cam.near).all(-1)
    return uv[faces][ok], face_group[ok], faces[ok]


def _signed_distance(pix: torch.Tensor, tri: torch.Tensor) -> torch.Tensor:
    """pix [B, P, 2], tri [B, M, 3, 2] -> signed distance [B, P, M] (negative inside)."""
    p = pix[:, :, None, None, :]  # [B, P, 1, 1, 2]
    a = tri[:, None]  # [B, 1, M, 3, 2]
    b = torch.roll(tri, -1, dims=2)[:, None]
    ab = b - a
    t = (((p - a) * ab).sum(-1) / (ab * ab).sum(-1).clamp_min(1e-12)).clamp(0, 1)
    dist = ((a + t[..., None] * ab - p).pow(2).sum(-1) + 1e-12).sqrt().amin(-1)  # [B, P, M]
    cross = ab[..., 0] * (p - a)[..., 1] - ab[..., 1] * (p - a)[..., 0]  # [B, P, M, 3]
    inside = (cross >= 0).all(-1) | (cross <= 0).all(-1)
    return torch.where(inside, -dist, dist)


def _coverage(pix, tri, group, valid, alpha, sigma):
    """pix [B, P, 2]; tri [B, M, 3, 2]; group [B, M] primitive of each face; valid [B, M]; alpha [G]."""
    d = _signed_distance(pix, tri)
    d = torch.where(valid[:, None, :], d, torch.full_like(d, float("inf")))
    G = alpha.shape[0]
    dmin = torch.full(d.shape[:2] + (G,), float("inf")).scatter_reduce(
        2, group[:, None, :].expand_as(d), d, reduce="amin", include_self=True)  # [B, P, G]
    present = torch.isfinite(dmin)
    a = torch.where(present, torch.exp(-dmin.clamp_min(0).nan_to_num(posinf=0.0) / sigma) * alpha, torch.zeros_like(dmin))
    return 1 - torch.prod(1 - a.clamp_max(1 - 1e-6), dim=-1)


def soft_silhouette_brute_force(vertices, faces, face_group, alpha, cam: Camera, sigma: float) -> torch.Tensor:
    """vertices [V, 3] world, faces [F, 3], face_group [F] (primitive index), alpha [G] -> mask [H, W]."""
    tri, group, _ = _project_faces(vertices, faces, face_group, cam)
    pix = cam.pixel_centres().reshape(1, -1, 2)
    if tri.shape[0] == 0:
        return torch.zeros(cam.height, cam.width)
    valid = torch.ones(1, tri.shape[0], dtype=torch.bool)
    return _coverage(pix, tri[None], group[None], valid, alpha, sigma).reshape(cam.height, cam.width)


def face_tile_lists(tri: torch.Tensor, width: int, height: int, tile: int, grow: float) -> torch.Tensor:
    """Per-tile face indices [n_tiles, M] (-1 padded, ascending): faces whose 2D box grown by
    `grow` pixels touches the tile. tri [F, 3, 2]."""
    tiles_x, tiles_y = math.ceil(width / tile), math.ceil(height / tile)
    lo = tri.detach().amin(1) - grow
    hi = tri.detach().amax(1) + grow
    tx0, ty0 = (lo[:, 0] / tile).floor().clamp(0, tiles_x).long(), (lo[:, 1] / tile).floor().clamp(0, tiles_y).long()
    tx1, ty1 = (hi[:, 0] / tile).floor().clamp(-1, tiles_x - 1).long(), (hi[:, 1] / tile).floor().clamp(-1, tiles_y - 1).long()
    ty_grid, tx_grid = torch.meshgrid(torch.arange(tiles_y), torch.arange(tiles_x), indexing="ij")
    tx_grid, ty_grid = tx_grid.reshape(-1, 1), ty_grid.reshape(-1, 1)
    member = (tx_grid >= tx0) & (tx_grid <= tx1) & (ty_grid >= ty0) & (ty_grid <= ty1)  # [n_tiles, F]
    M = max(int(member.sum(1).max()) if member.numel() else 0, 1)
    order = torch.argsort((~member).to(torch.int8), dim=1, stable=True)[:, :M]
    valid = torch.gather(member, 1, order)
    return torch.where(valid, order, torch.full_like(order, -1))


def soft_silhouette(vertices, faces, face_group, alpha, cam: Camera, sigma: float, tile: int = 16,
                    max_batch_elems: int = 2 ** 22) -> torch.Tensor:
    """Tile-binned soft silhouette; same inputs and output as the brute-force version."""
    tri, group, _ = _project_faces(vertices, faces, face_group, cam)
    H, W = cam.height, cam.width
    tiles_x, tiles_y = math.ceil(W / tile), math.ceil(H / tile)
    if tri.shape[0] == 0:
        return torch.zeros(H, W)
    lists = face_tile_lists(tri, W, H, tile, CUTOFF * sigma)
    Hp, Wp = tiles_y * tile, tiles_x * tile
    ys, xs = torch.meshgrid(torch.arange(Hp, dtype=torch.float32) + 0.5, torch.arange(Wp, dtype=torch.float32) + 0.5, indexing="ij")
    pix = torch.stack([xs, ys], -1).reshape(tiles_y, tile, tiles_x, tile, 2).permute(0, 2, 1, 3, 4).reshape(-1, tile * tile, 2)
    out = torch.zeros(tiles_y * tiles_x, tile * tile)
    counts = (lists >= 0).sum(1)
    active = torch.nonzero(counts > 0).flatten()
    active = active[torch.argsort(counts[active])]
    pieces, which = [], []
    i = 0
    while i < len(active):
        j = i + 1
        while j < len(active) and (j - i + 1) * tile * tile * int(counts[active[j]]) * 3 <= max_batch_elems:
            j += 1
        batch = active[i:j]
        idx = lists[batch, : int(counts[batch].max())]
        safe = idx.clamp_min(0)
        pieces.append(_coverage(pix[batch], tri[safe], group[safe], idx >= 0, alpha, sigma))
        which.append(batch)
        i = j
    if pieces:
        out = out.index_put((torch.cat(which),), torch.cat(pieces))
    return out.reshape(tiles_y, tiles_x, tile, tile).permute(0, 2, 1, 3).reshape(Hp, Wp)[:H, :W]
