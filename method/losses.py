"""D-Prism's loss terms (Sec. 3.2.2). Each is a plain function of tensors."""
from __future__ import annotations

import functools

import torch
from torch.nn import functional as F

from .primitives import radial_sdf, superquadric_volume
from .rotation import rotation_6d_to_matrix, so3_angle


def _gaussian_taps(size: int = 11, sigma: float = 1.5) -> torch.Tensor:
    g = torch.exp(-((torch.arange(size, dtype=torch.float32) - size // 2) ** 2) / (2 * sigma ** 2))
    return g / g.sum()


def _gaussian_window(size: int = 11, sigma: float = 1.5) -> torch.Tensor:
    g = _gaussian_taps(size, sigma)
    return (g[:, None] * g[None, :])[None, None]


_C1, _C2 = 0.01 ** 2, 0.03 ** 2


def _ssim_from_moments(mu_x, mu_y, xx, yy, xy) -> torch.Tensor:
    sxx, syy, sxy = xx - mu_x ** 2, yy - mu_y ** 2, xy - mu_x * mu_y
    return (((2 * mu_x * mu_y + _C1) * (2 * sxy + _C2)) / ((mu_x ** 2 + mu_y ** 2 + _C1) * (sxx + syy + _C2))).mean()


def ssim_conv(img: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    """Differentiable SSIM (11-tap Gaussian, sigma 1.5, zero padding, as 3DGS's loss_utils.ssim),
    images [H, W, C]: the readable reference of `ssim_torch`, one 2D convolution per moment."""
    x, y = img.permute(2, 0, 1)[:, None], ref.permute(2, 0, 1)[:, None]
    w = _gaussian_window().to(img)
    blur = lambda a: F.conv2d(a, w, padding=5)  # noqa: E731
    return _ssim_from_moments(blur(x), blur(y), blur(x * x), blur(y * y), blur(x * y))


@functools.lru_cache(maxsize=8)
def _blur_matrix(n: int, size: int = 11, sigma: float = 1.5) -> torch.Tensor:
    """[n, n] banded matrix B with (B v)[i] = sum_k g[k] v[i + k - size // 2], zero outside [0, n):
    the 1D Gaussian filter with zero padding as a matrix."""
    g, r = _gaussian_taps(size, sigma), size // 2
    i = torch.arange(n)
    offset = i[None, :] - i[:, None] + r  # tap index of column j in row i
    inside = (offset >= 0) & (offset < size)
    return torch.where(inside, g[offset.clamp(0, size - 1)], torch.zeros(()))


def ssim_torch(img: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    """SSIM of `ssim_conv` (the same window and zero padding) with the separable Gaussian as two
    banded matrix products, B_H X B_W^T, over all five moment maps at once: a handful of calls per
    image instead of five convolutions, whose backward dominated a 64 px training step (equal to
    ssim_conv to float rounding; tests/test_dprism.py)."""
    H, W, _ = img.shape
    x, y = img.permute(2, 0, 1), ref.permute(2, 0, 1)
    maps = torch.stack([x, y, x * x, y * y, x * y])  # [5, C, H, W]
    blurred = _blur_matrix(H).to(img) @ maps @ _blur_matrix(W).to(img).T
    return _ssim_from_moments(*blurred.unbind(0))


def loss_gs(rgb: torch.Tensor, gt: torch.Tensor, ssim_weight: float = 0.2) -> torch.Tensor:
    """L_gs = (1 - w) |rgb - gt|_1 + w (1 - SSIM(rgb, gt)) (3DGS, w = 0.2)."""
    return (1 - ssim_weight) * (rgb - gt).abs().mean() + ssim_weight * (1 - ssim_torch(rgb, gt))


def loss_mask(mask: torch.Tensor, gt_mask: torch.Tensor) -> torch.Tensor:
    """Mean squared error between the rasterised primitive mask and the GT mask, both [H, W]."""
    return (mask - gt_mask).pow(2).mean()


def loss_over(points_world: torch.Tensor, T: torch.Tensor, R: torch.Tensor, e: torch.Tensor, s: torch.Tensor,
              alpha: torch.Tensor, temperature: float = 0.005, limit: float = 1.95) -> torch.Tensor:
    """L_over (DBW): occ_k(x) = sigmoid(-sdf_k(x) / 0.005) alpha_k at points x sampled inside the
    primitives; L = mean_x max(sum_k occ_k(x) - 1.95, 0). points_world [N, 3]; T [K, 3]; R [K, 3, 3]."""
    local = torch.einsum("kji,knj->kni", R, points_world[None] - T[:, None])  # R^T (x - T)
    occ = torch.sigmoid(-radial_sdf(local, e, s) / temperature) * alpha[:, None]
    return (occ.sum(0) - limit).clamp_min(0).mean()


def loss_parsi(alpha: torch.Tensor) -> torch.Tensor:
    """L_parsi (DBW) = mean sqrt(alpha)."""
    return alpha.clamp_min(1e-8).sqrt().mean()


def loss_vol(e: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    """L_vol = mean over primitives of 1 / V (penalises vanishing primitives). The trainer passes
    the learnable, s_scene-free scales, so V is O(1) at initialisation."""
    return (1.0 / superquadric_volume(e, s).clamp_min(1e-8)).mean()


def loss_smooth(dT: torch.Tensor, rot6d: torch.Tensor) -> torch.Tensor:
    """L_smooth on three consecutive timestamps (t-1, t, t+1). dT [3, K, 3]; rot6d [3, K, 6] the
    deformed rotations. a_t = dT_t - dT_{t-1}; delta_t = R_t R_{t-1}^T;
    L = mean |a_{t+1} - a_t| + mean angle(delta_{t+1} delta_t^T)."""
    a0, a1 = dT[1] - dT[0], dT[2] - dT[1]
    R = rotation_6d_to_matrix(rot6d)
    d0, d1 = R[1] @ R[0].transpose(-1, -2), R[2] @ R[1].transpose(-1, -2)
    return (a1 - a0).abs().mean() + so3_angle(d1 @ d0.transpose(-1, -2)).mean()


def loss_trans(dT: torch.Tensor) -> torch.Tensor:
    """L_trans = (1/3) sum |dT| per primitive, averaged: mean |dT|."""
    return dT.abs().mean()


def loss_range(T: torch.Tensor, box: torch.Tensor, pad: float) -> torch.Tensor:
    """Ours (not in the paper): mean over primitives of the L2 distance of each posed centre T [K, 3]
    outside the motion range box [2, 3] grown by `pad` x its extent on every side; 0 inside. Keeps
    primitives where the object can be: outside a training crop a primitive gets no mask gradient
    and would otherwise drift away for good."""
    lo, hi = box[0], box[1]
    margin = pad * (hi - lo)
    outside = torch.relu(lo - margin - T) + torch.relu(T - hi - margin)
    return outside.norm(dim=-1).mean()


def loss_back(dT_forward: torch.Tensor, dT_backward: torch.Tensor) -> torch.Tensor:
    """L_back = mean |dT_forw - dT_backw|: the inverse network must undo the forward offset."""
    return (dT_forward - dT_backward).abs().mean()
