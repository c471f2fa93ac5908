"""Compiled CPU kernels (C++ / OpenMP, `csrc/cpu_kernels.cpp`) wrapped as autograd Functions.

Built once at first use with torch.utils.cpp_extension (cached under TORCH_EXTENSIONS_DIR, default
~/.cache/torch_extensions; `make setup` triggers the build). Where it cannot build, `available()`
is False, one line says why, and the renderers use the pure-PyTorch path.
"""
from __future__ import annotations

from pathlib import Path

import torch

from dynprim_bench.compiled import Extension

from .camera import Camera
from .silhouette_torch import CUTOFF, _project_faces, face_tile_lists
from .splat_torch import Projected, tile_lists

_EXTENSION = Extension("dprism_cpu_kernels", Path(__file__).with_name("csrc") / "cpu_kernels.cpp",
                       "D-Prism compiled CPU kernels", "using the pure-PyTorch renderers", openmp=True)
load = _EXTENSION.load


def available() -> bool:
    return load() is not None


class _Splat(torch.autograd.Function):
    @staticmethod
    def forward(ctx, means2d, conics, opac, colours, lists, bg, H, W, tile):
        args = [t.contiguous().float() for t in (means2d, conics, opac, colours)]
        image, final_T, n_contrib = _EXTENSION.module.splat_forward(*args, lists.contiguous(), bg.contiguous().float(), H, W, tile)
        ctx.save_for_backward(*args, lists, bg, final_T, n_contrib)
        ctx.dims = (H, W, tile)
        return image, 1 - final_T

    @staticmethod
    def backward(ctx, grad_image, grad_alpha):
        means2d, conics, opac, colours, lists, bg, final_T, n_contrib = ctx.saved_tensors
        H, W, tile = ctx.dims
        g = _EXTENSION.module.splat_backward(means2d, conics, opac, colours, lists, bg.float(), final_T, n_contrib,
                                   grad_image.contiguous(), grad_alpha.contiguous(), H, W, tile)
        return g[0], g[1], g[2], g[3], None, None, None, None, None


class _Silhouette(torch.autograd.Function):
    @staticmethod
    def forward(ctx, tri, group, alpha, lists, sigma, H, W, tile):
        tri, alpha, group = tri.contiguous().float(), alpha.contiguous().float(), group.contiguous().long()
        mask = _EXTENSION.module.silhouette_forward(tri, group, alpha, lists.contiguous(), sigma, H, W, tile)
        ctx.save_for_backward(tri, group, alpha, lists, mask)
        ctx.dims = (sigma, H, W, tile)
        return mask

    @staticmethod
    def backward(ctx, grad_mask):
        tri, group, alpha, lists, mask = ctx.saved_tensors
        sigma, H, W, tile = ctx.dims
        d_tri, d_alpha = _EXTENSION.module.silhouette_backward(tri, group, alpha, lists, sigma, mask, grad_mask.contiguous(), H, W, tile)
        return d_tri, None, d_alpha, None, None, None, None, None


def rasterize_tiles_cpp(p: Projected, cam: Camera, bg: torch.Tensor, tile: int = 16):
    lists, _, _ = tile_lists(p, cam, tile)
    return _Splat.apply(p.means2d, p.conics, p.opacities, p.colours, lists, bg, cam.height, cam.width, tile)


def soft_silhouette_cpp(vertices, faces, face_group, alpha, cam: Camera, sigma: float, tile: int = 16) -> torch.Tensor:
    tri, group = _project_faces(vertices, faces, face_group, cam)
    if tri.shape[0] == 0:
        return torch.zeros(cam.height, cam.width)
    lists = face_tile_lists(tri, cam.width, cam.height, tile, CUTOFF * sigma)
    return _Silhouette.apply(tri, group, alpha, lists, float(sigma), cam.height, cam.width, tile)
