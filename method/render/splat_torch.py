"""Gaussian splatting in pure PyTorch: the readable reference (and the CPU backend).

Projection follows 3DGS (EWA splatting, Zwicker et al.): Sigma2D = J W Sigma W^T J^T + 0.3 I.
Compositing is front to back in depth order: alpha_i = min(0.99, o_i exp(-0.5 d^T Sigma2D^-1 d)),
skipped below 1/255; C = sum_i alpha_i T_i c_i + T_final bg, T_i = prod_{j<i} (1 - alpha_j), and a
pixel stops at the first Gaussian after which T would fall below 1e-4 (3DGS's early termination).

`rasterize_tiles` bins Gaussians into 16x16 tiles by their footprint and evaluates each tile
against its own depth-sorted list only; `rasterize_brute_force` evaluates every pixel against every
Gaussian. The footprint radius is where alpha falls below 1/255 even at opacity 1
(sqrt(2 ln 255) sigma), so the two agree up to summation order.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from .camera import Camera

ALPHA_MIN, ALPHA_MAX, T_MIN, DILATION = 1.0 / 255.0, 0.99, 1e-4, 0.3
RADIUS_SIGMAS = math.sqrt(2 * math.log(255.0))


@dataclass
class Projected:
    means2d: torch.Tensor  # [N, 2] pixels
    conics: torch.Tensor  # [N, 3] (a, b, c) of the inverse 2D covariance
    depths: torch.Tensor  # [N]
    radii: torch.Tensor  # [N] pixels, 0 = culled
    opacities: torch.Tensor  # [N]
    colours: torch.Tensor  # [N, C]


def project_gaussians(means: torch.Tensor, covs: torch.Tensor, opacities: torch.Tensor, colours: torch.Tensor,
                      cam: Camera) -> Projected:
    """means [N, 3], covs [N, 3, 3] world; opacities [N]; colours [N, C]."""
    x = cam.to_camera(means)
    z = x[:, 2]
    valid = z > cam.near
    zc = z.clamp_min(cam.near)
    # clamp the view-space x/y as 3DGS does (limits 1.3 x the half field of view)
    lim_x, lim_y = 1.3 * (cam.width / 2) / cam.fx, 1.3 * (cam.height / 2) / cam.fy
    tx = (x[:, 0] / zc).clamp(-lim_x, lim_x) * zc
    ty = (x[:, 1] / zc).clamp(-lim_y, lim_y) * zc
    zero = torch.zeros_like(zc)
    J = torch.stack([cam.fx / zc, zero, -cam.fx * tx / zc ** 2, zero, cam.fy / zc, -cam.fy * ty / zc ** 2], -1).reshape(-1, 2, 3)
    W = cam.w2c[:3, :3]
    cov2d = J @ W @ covs @ W.T @ J.transpose(1, 2)
    a = cov2d[:, 0, 0] + DILATION
    b = cov2d[:, 0, 1]
    c = cov2d[:, 1, 1] + DILATION
    det = (a * c - b * b).clamp_min(1e-12)
    conics = torch.stack([c / det, -b / det, a / det], -1)
    mid = (a + c) / 2
    lam = mid + (mid * mid - det).clamp_min(0.1).sqrt()
    radii = torch.ceil(RADIUS_SIGMAS * lam.sqrt()).detach()
    means2d = cam.project(x)
    radii = torch.where(valid, radii, torch.zeros_like(radii))
    return Projected(means2d, conics, z, radii, opacities, colours)


def _composite(pix: torch.Tensor, p: Projected, idx: torch.Tensor, bg: torch.Tensor):
    """pix [B, P, 2]; idx [B, M] depth-sorted Gaussian indices (-1 = padding) -> colour [B, P, C], alpha [B, P]."""
    pad = idx < 0
    safe = idx.clamp_min(0)
    d = pix[:, :, None, :] - p.means2d[safe][:, None, :, :]  # [B, P, M, 2]
    con = p.conics[safe][:, None]  # [B, 1, M, 3]
    power = -0.5 * (con[..., 0] * d[..., 0] ** 2 + con[..., 2] * d[..., 1] ** 2) - con[..., 1] * d[..., 0] * d[..., 1]
    alpha = (p.opacities[safe][:, None] * torch.exp(power)).clamp_max(ALPHA_MAX)
    keep = (power <= 0) & (alpha >= ALPHA_MIN) & ~pad[:, None, :]
    alpha = torch.where(keep, alpha, torch.zeros_like(alpha))
    trans_after = torch.cumprod(1 - alpha, dim=-1)
    trans_before = torch.cat([torch.ones_like(trans_after[..., :1]), trans_after[..., :-1]], -1)
    alive = trans_after >= T_MIN  # early termination: the Gaussian that would cross T_MIN is excluded
    weights = torch.where(alive, alpha * trans_before, torch.zeros_like(alpha))
    colour = torch.einsum("bpm,bmc->bpc", weights, p.colours[safe])
    t_final = 1 - weights.sum(-1)
    return colour + t_final[..., None] * bg, 1 - t_final


def rasterize_brute_force(p: Projected, cam: Camera, bg: torch.Tensor):
    """Every pixel against every visible Gaussian (depth-sorted). -> rgb [H, W, C], alpha [H, W]."""
    order = torch.argsort(p.depths.detach())
    order = order[p.radii[order] > 0]
    pix = cam.pixel_centres().reshape(1, -1, 2)
    colour, alpha = _composite(pix, p, order[None], bg)
    return colour.reshape(cam.height, cam.width, -1), alpha.reshape(cam.height, cam.width)


def tile_lists(p: Projected, cam: Camera, tile: int) -> tuple[torch.Tensor, int, int]:
    """Per-tile depth-sorted Gaussian indices [n_tiles, M] (-1 padded) from each footprint's box."""
    tiles_x, tiles_y = math.ceil(cam.width / tile), math.ceil(cam.height / tile)
    m, r = p.means2d.detach(), p.radii
    x0 = ((m[:, 0] - r) / tile).floor().clamp(0, tiles_x).long()
    x1 = ((m[:, 0] + r) / tile).floor().clamp(-1, tiles_x - 1).long()
    y0 = ((m[:, 1] - r) / tile).floor().clamp(0, tiles_y).long()
    y1 = ((m[:, 1] + r) / tile).floor().clamp(-1, tiles_y - 1).long()
    nx, ny = (x1 - x0 + 1).clamp_min(0), (y1 - y0 + 1).clamp_min(0)
    count = torch.where(r > 0, nx * ny, torch.zeros_like(nx))
    order = torch.argsort(p.depths.detach())  # global depth order, kept within tiles by a stable sort
    count_o = count[order]
    gauss = torch.repeat_interleave(order, count_o)
    if gauss.numel() == 0:
        return torch.full((tiles_x * tiles_y, 1), -1, dtype=torch.long), tiles_x, tiles_y
    start = torch.cumsum(count_o, 0) - count_o
    local = torch.arange(gauss.numel()) - torch.repeat_interleave(start, count_o)
    nxg = nx[gauss]
    tx, ty = x0[gauss] + local % nxg, y0[gauss] + local // nxg
    tile_id = ty * tiles_x + tx
    tile_sorted, perm = torch.sort(tile_id, stable=True)
    gauss = gauss[perm]
    per_tile = torch.bincount(tile_sorted, minlength=tiles_x * tiles_y)
    M = int(per_tile.max())
    first = torch.cumsum(per_tile, 0) - per_tile
    slot = torch.arange(gauss.numel()) - first[tile_sorted]
    lists = torch.full((tiles_x * tiles_y, max(M, 1)), -1, dtype=torch.long)
    lists[tile_sorted, slot] = gauss
    return lists, tiles_x, tiles_y


def rasterize_tiles(p: Projected, cam: Camera, bg: torch.Tensor, tile: int = 16, max_batch_elems: int = 2 ** 24):
    """Tile-based rasterisation. -> rgb [H, W, C], alpha [H, W]."""
    lists, tiles_x, tiles_y = tile_lists(p, cam, tile)
    H, W = cam.height, cam.width
    Hp, Wp = tiles_y * tile, tiles_x * tile
    ys, xs = torch.meshgrid(torch.arange(Hp, dtype=torch.float32) + 0.5, torch.arange(Wp, dtype=torch.float32) + 0.5, indexing="ij")
    pix = torch.stack([xs, ys], -1).reshape(tiles_y, tile, tiles_x, tile, 2).permute(0, 2, 1, 3, 4).reshape(-1, tile * tile, 2)
    counts = (lists >= 0).sum(1).clamp_min(1)
    # batches of tiles with similar list lengths bound the padded [B, P, M] tensors
    n = lists.shape[0]
    by_count = torch.argsort(counts)
    pieces_c, pieces_a, pieces_i = [], [], []
    i = 0
    while i < n:
        j = i + 1
        while j < n and (j - i + 1) * tile * tile * int(counts[by_count[j]]) <= max_batch_elems:
            j += 1
        batch = by_count[i:j]
        c, a = _composite(pix[batch], p, lists[batch, : int(counts[batch].max())], bg)
        pieces_c.append(c)
        pieces_a.append(a)
        pieces_i.append(batch)
        i = j
    order = torch.argsort(torch.cat(pieces_i))
    out_c = torch.cat(pieces_c)[order]
    out_a = torch.cat(pieces_a)[order]
    img = out_c.reshape(tiles_y, tiles_x, tile, tile, -1).permute(0, 2, 1, 3, 4).reshape(Hp, Wp, -1)[:H, :W]
    alpha = out_a.reshape(tiles_y, tiles_x, tile, tile).permute(0, 2, 1, 3).reshape(Hp, Wp)[:H, :W]
    return img, alpha
