"""GPU backend for the Gaussians: gsplat's CUDA rasteriser (imported only here, only on CUDA)."""
from __future__ import annotations

import torch

from .camera import Camera


def render_gsplat(means, covs, opacities, colours, cam: Camera, bg: torch.Tensor):
    from gsplat import rasterization

    dev = means.device
    K = torch.tensor([[cam.fx, 0, cam.cx], [0, cam.fy, cam.cy], [0, 0, 1.0]], device=dev)
    rgb, alpha, _ = rasterization(means, None, None, opacities, colours, cam.w2c.to(dev)[None], K[None],
                                  cam.width, cam.height, covars=covs, near_plane=cam.near,
                                  backgrounds=bg.to(dev)[None], packed=False)
    return rgb[0], alpha[0, ..., 0]
