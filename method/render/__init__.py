"""Renderers behind one interface: `render_gaussians` (splatting) and `render_silhouette` (soft
mask of the primitive meshes). Backends: "torch", the pure-PyTorch reference; "cpp", compiled
C++/OpenMP CPU kernels with the same outputs (falls back to "torch", with one line, where it
cannot build); "gsplat", gsplat's CUDA rasteriser for the Gaussians. "auto": gsplat on CUDA, else cpp."""
from __future__ import annotations

import torch

from .camera import Camera
from .silhouette_torch import soft_silhouette
from .splat_torch import project_gaussians, rasterize_tiles

__all__ = ["Camera", "render_gaussians", "render_silhouette", "render_view", "resolve_backend"]


def resolve_backend(name: str) -> str:
    if name == "auto":
        if torch.cuda.is_available():
            try:
                import gsplat  # noqa: F401
                return "gsplat"
            except ImportError:
                pass
        name = "cpp"
    if name == "cpp":
        from . import cpu_ext
        return "cpp" if cpu_ext.available() else "torch"
    if name not in ("torch", "gsplat"):
        raise ValueError(f"unknown render backend {name!r} (auto, torch, cpp, gsplat)")
    return name


def render_gaussians(means, covs, opacities, colours, cam: Camera, bg: torch.Tensor, backend: str = "torch"):
    """-> rgb [H, W, C], alpha [H, W]."""
    if backend == "gsplat":
        from .gsplat_backend import render_gsplat
        return render_gsplat(means, covs, opacities, colours, cam, bg)
    if backend == "cpp":
        from .cpu_ext import rasterize_tiles_cpp
        return rasterize_tiles_cpp(project_gaussians(means, covs, opacities, colours, cam), cam, bg)
    return rasterize_tiles(project_gaussians(means, covs, opacities, colours, cam), cam, bg)


def front_facing(vertices: torch.Tensor, faces: torch.Tensor, camera_centre: torch.Tensor) -> torch.Tensor:
    """[K, F] bool: the faces of K closed, consistently wound meshes (vertices [K, V, 3] world,
    shared faces [F, 3]) that turn one side to the camera (the front faces for outward winding).
    Either half of a closed mesh covers its whole silhouette, and a pixel's distance to the
    silhouette is the distance to the nearest face of that half, so the soft silhouette of these
    faces alone is the same mask (measured on trained runs: within 2e-5) for half the work."""
    tri = vertices[:, faces]  # [K, F, 3, 3]
    normal = torch.cross(tri[:, :, 1] - tri[:, :, 0], tri[:, :, 2] - tri[:, :, 0], dim=-1)
    return (normal * (tri.mean(2) - camera_centre)).sum(-1) < 0


def render_silhouette(vertices, faces, face_group, alpha, cam: Camera, sigma: float, backend: str = "torch") -> torch.Tensor:
    """Soft mask [H, W] of meshes (vertices [V, 3], faces [F, 3]) grouped into primitives
    (face_group [F]) with opacities alpha [G]. On CUDA tensors (the gsplat backend) the PyTorch
    reference runs on the GPU."""
    if backend in ("cpp", "gsplat") and not vertices.is_cuda:  # the compiled kernel is CPU-only
        from . import cpu_ext
        if cpu_ext.available():
            return cpu_ext.soft_silhouette_cpp(vertices, faces, face_group, alpha, cam, sigma)
    return soft_silhouette(vertices, faces, face_group, alpha, cam, sigma)


def render_view(means, covs, opacities, colours, bg, vertices, faces, face_group, alpha, cam: Camera, sigma: float,
                backend: str = "torch"):
    """(rgb [H, W, C], alpha [H, W], mask [H, W]): `render_gaussians` and `render_silhouette` of
    one view. With the "cpp" backend both run in one compiled call each way (forward, backward),
    their tiles shared out over the threads together."""
    if backend == "cpp":
        from . import cpu_ext
        return cpu_ext.render_view_cpp(project_gaussians(means, covs, opacities, colours, cam), bg, vertices, faces,
                                       face_group, alpha, cam, sigma)
    rgb, a = render_gaussians(means, covs, opacities, colours, cam, bg, backend)
    return rgb, a, render_silhouette(vertices, faces, face_group, alpha, cam, sigma, backend)
