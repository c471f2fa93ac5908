"""Compiled CPU kernels (C++ / OpenMP, `csrc/cpu_kernels.cpp`) wrapped as autograd Functions.

Built once at first use with torch.utils.cpp_extension (cached under TORCH_EXTENSIONS_DIR, default
~/.cache/torch_extensions; `make setup` triggers the build). Where it cannot build, `available()`
is False, one line says why, and the renderers use the pure-PyTorch path.
"""
from __future__ import annotations

import contextlib
from pathlib import Path

import torch

from dynprim_bench.compiled import Extension

from .camera import Camera
from .silhouette_torch import CUTOFF, _project_faces, face_tile_lists
from .splat_torch import Projected, tile_lists

_EXTENSION = Extension("dprism_cpu_kernels", [Path(__file__).with_name("csrc") / f for f in ("cpu_kernels.cpp", "surfels.cpp")],
                       "D-Prism compiled CPU kernels", "using the pure-PyTorch renderers", openmp=True)
load = _EXTENSION.load


def available() -> bool:
    return load() is not None


_THREADS: int | None = None  # None: torch's intra-op thread count at each call


def kernel_threads() -> int:
    return _THREADS or torch.get_num_threads()


@contextlib.contextmanager
def threads_for_kernels(n: int):
    """Inside: the compiled kernels run on n threads and every other torch call on one. At D-Prism's
    64 px training size an ATen call is too small to share out: each parallel region wakes a
    sleeping OpenMP thread (OMP_WAIT_POLICY=PASSIVE), and at 2 threads a step took longer than at 1
    (benchmarks/train_profile.py). The kernels' tiles are worth sharing."""
    global _THREADS
    before, before_torch = _THREADS, torch.get_num_threads()
    _THREADS = n
    torch.set_num_threads(1)
    try:
        yield
    finally:
        _THREADS = before
        torch.set_num_threads(before_torch)


class _Splat(torch.autograd.Function):
    @staticmethod
    def forward(ctx, means2d, conics, opac, colours, lists, bg, H, W, tile):
        args = [t.contiguous().float() for t in (means2d, conics, opac, colours)]
        image, final_T, n_contrib = _EXTENSION.module.splat_forward(*args, lists.contiguous(), bg.contiguous().float(), H, W, tile,
                                                                    kernel_threads())
        ctx.save_for_backward(*args, lists, bg, final_T, n_contrib)
        ctx.dims = (H, W, tile)
        return image, 1 - final_T

    @staticmethod
    def backward(ctx, grad_image, grad_alpha):
        means2d, conics, opac, colours, lists, bg, final_T, n_contrib = ctx.saved_tensors
        H, W, tile = ctx.dims
        g = _EXTENSION.module.splat_backward(means2d, conics, opac, colours, lists, bg.float(), final_T, n_contrib,
                                   grad_image.contiguous(), grad_alpha.contiguous(), H, W, tile, kernel_threads())
        return g[0], g[1], g[2], g[3], None, None, None, None, None


class _Silhouette(torch.autograd.Function):
    @staticmethod
    def forward(ctx, tri, group, face_vertices, alpha, lists, sigma, H, W, tile):
        tri, alpha, group = tri.contiguous().float(), alpha.contiguous().float(), group.contiguous().long()
        mask, ordered, rec_j, rec_d, n_seen = _EXTENSION.module.silhouette_forward(
            tri, group, face_vertices.contiguous().long(), alpha, lists.contiguous(), sigma, H, W, tile, kernel_threads())
        ctx.save_for_backward(tri, group, alpha, ordered, mask, rec_j, rec_d, n_seen)
        ctx.dims = (sigma, H, W, tile)
        return mask

    @staticmethod
    def backward(ctx, grad_mask):
        tri, group, alpha, lists, mask, rec_j, rec_d, n_seen = ctx.saved_tensors
        sigma, H, W, tile = ctx.dims
        d_tri, d_alpha = _EXTENSION.module.silhouette_backward(tri, group, alpha, lists, sigma, mask, grad_mask.contiguous(),
                                                               rec_j, rec_d, n_seen, H, W, tile, kernel_threads())
        return d_tri, None, None, d_alpha, None, None, None, None, None


class _View(torch.autograd.Function):
    """Splat and silhouette of one view, tile binning included, in one compiled call each way."""

    @staticmethod
    def forward(ctx, means2d, conics, opac, colours, radii, depths, bg, tri, group, face_vertices, alpha, sigma, grow, H, W, tiles):
        splat = [t.contiguous().float() for t in (means2d, conics, opac, colours)]
        sil = (tri.contiguous().float(), group.contiguous().long(), face_vertices.contiguous().long(), alpha.contiguous().float())
        bg = bg.contiguous().float()
        (image, final_T, n_contrib, glists, mask, flists, rec_j, rec_d,
         n_seen) = _EXTENSION.module.view_forward(*splat, radii.detach().contiguous().float(), depths.detach().contiguous().float(),
                                                  bg, *sil, sigma, grow, H, W, *tiles, kernel_threads())
        ctx.save_for_backward(*splat, bg, glists, final_T, n_contrib, *sil, flists, mask, rec_j, rec_d, n_seen)
        ctx.dims = (sigma, H, W, tiles)
        return image, 1 - final_T, mask

    @staticmethod
    def backward(ctx, grad_image, grad_alpha, grad_mask):
        (m, con, op, col, bg, glists, final_T, n_contrib, tri, group, _face_vertices, alpha, flists, mask, rec_j, rec_d,
         n_seen) = ctx.saved_tensors
        sigma, H, W, tiles = ctx.dims
        g = _EXTENSION.module.view_backward(m, con, op, col, bg, glists, final_T, n_contrib, grad_image.contiguous(),
                                            grad_alpha.contiguous(), tri, group, alpha, sigma, flists, mask,
                                            grad_mask.contiguous(), rec_j, rec_d, n_seen, H, W, *tiles, kernel_threads())
        return g[0], g[1], g[2], g[3], None, None, None, g[4], None, None, g[5], None, None, None, None, None


class _Surfels(torch.autograd.Function):
    @staticmethod
    def forward(ctx, centres, sh, neighbours, cam_args):
        centres, sh = centres.contiguous().float(), sh.contiguous().float()
        means2d, conics, depths, radii, colours = _EXTENSION.module.surfel_project_forward(
            centres, neighbours.contiguous(), sh, *cam_args, kernel_threads())
        ctx.save_for_backward(centres, sh, neighbours)
        ctx.cam_args = cam_args
        ctx.mark_non_differentiable(depths, radii)
        return means2d, conics, depths, radii, colours

    @staticmethod
    def backward(ctx, g_means2d, g_conics, _g_depths, _g_radii, g_colours):
        centres, sh, neighbours = ctx.saved_tensors
        d_centres, d_sh = _EXTENSION.module.surfel_project_backward(
            centres, neighbours, sh, *ctx.cam_args, g_means2d.contiguous(), g_conics.contiguous(), g_colours.contiguous(),
            kernel_threads())
        return d_centres, d_sh, None, None


def project_bound_gaussians_cpp(centres, neighbours, sh, opacities, cam: Camera) -> Projected:
    """splat_torch.project_gaussians of BoundGaussians' covariances (no refinement offsets) and SH
    colours (degree 0 or 1), from their centres, in one compiled call each way."""
    cam_args = (cam.w2c.contiguous().float(), cam.fx, cam.fy, cam.cx, cam.cy, cam.near, cam.width, cam.height)
    means2d, conics, depths, radii, colours = _Surfels.apply(centres, sh, neighbours, cam_args)
    return Projected(means2d, conics, depths, radii, opacities, colours)


def rasterize_tiles_cpp(p: Projected, cam: Camera, bg: torch.Tensor, tile: int = 16):
    lists, _, _ = tile_lists(p, cam, tile)
    return _Splat.apply(p.means2d, p.conics, p.opacities, p.colours, lists, bg, cam.height, cam.width, tile)


def soft_silhouette_cpp(vertices, faces, face_group, alpha, cam: Camera, sigma: float, tile: int = 16) -> torch.Tensor:
    tri, group, kept = _project_faces(vertices, faces, face_group, cam)
    if tri.shape[0] == 0:
        return torch.zeros(cam.height, cam.width)
    lists = face_tile_lists(tri, cam.width, cam.height, tile, CUTOFF * sigma)
    return _Silhouette.apply(tri, group, kept, alpha, lists, float(sigma), cam.height, cam.width, tile)


# The splat's tile size only cuts the work (8 px: shorter per-tile lists at D-Prism's footprints,
# benchmarks/train_profile.py); the silhouette's also bounds which faces a pixel sees (the PyTorch twin's 16).
SPLAT_TILE, SILHOUETTE_TILE = 8, 16


def render_view_cpp(p: Projected, bg: torch.Tensor, vertices, faces, face_group, alpha, cam: Camera, sigma: float):
    """(rgb [H, W, C], alpha [H, W], mask [H, W]): rasterize_tiles_cpp and soft_silhouette_cpp of
    one view in one call (the same outputs; the tile lists are built in C++)."""
    tri, group, kept = _project_faces(vertices, faces, face_group, cam)
    return _View.apply(p.means2d, p.conics, p.opacities, p.colours, p.radii, p.depths, bg, tri, group, kept, alpha,
                       float(sigma), CUTOFF * float(sigma), cam.height, cam.width, (SPLAT_TILE, SILHOUETTE_TILE))

