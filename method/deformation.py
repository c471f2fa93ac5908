"""Deformation networks D(xi(T), xi(t)) -> (dT, dR) (D-Prism Sec. 3.1.3), in the form of
Deformable-3D-Gaussians' DeformNetwork: 8 x 256 ReLU MLP, Fourier encodings (with the raw input)
of T (k = 10) and t (k = 6), the encodings re-fed after layer 4, a final linear layer."""
from __future__ import annotations

import torch
from torch import nn


def fourier_encode(x: torch.Tensor, k: int) -> torch.Tensor:
    """[x, sin(2^i x), cos(2^i x) for i < k] -> [..., D (1 + 2k)]."""
    freqs = 2.0 ** torch.arange(k, dtype=x.dtype, device=x.device)
    xb = x[..., None, :] * freqs[:, None]  # [..., k, D]
    return torch.cat([x, torch.sin(xb).flatten(-2), torch.cos(xb).flatten(-2)], -1)


class DeformNetwork(nn.Module):
    def __init__(self, depth: int = 8, width: int = 256, k_pos: int = 10, k_time: int = 6,
                 zero_init_rotation: bool = True):
        super().__init__()
        self.k_pos, self.k_time, self.skip = k_pos, k_time, depth // 2
        in_ch = 3 * (1 + 2 * k_pos) + (1 + 2 * k_time)
        layers = [nn.Linear(in_ch, width)]
        for i in range(depth - 1):
            layers.append(nn.Linear(width + (in_ch if i == self.skip else 0), width))
        self.layers = nn.ModuleList(layers)
        self.d_T = nn.Linear(width, 3)
        self.d_R = nn.Linear(width, 6)
        # The paper zero-initialises the dT weights so primitives start in place; zeroing the dR
        # head too (ours) keeps the warm-up's frozen network from adding a random rotation.
        for head in (self.d_T, self.d_R) if zero_init_rotation else (self.d_T,):
            nn.init.zeros_(head.weight)
            nn.init.zeros_(head.bias)

    def forward(self, T: torch.Tensor, t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """T [K, 3], t [K, 1] (or a scalar broadcast) -> dT [K, 3], dR [K, 6]."""
        if t.dim() == 0 or t.numel() == 1:
            t = t.reshape(1, 1).expand(T.shape[0], 1)
        x = torch.cat([fourier_encode(T, self.k_pos), fourier_encode(t, self.k_time)], -1)
        h = x
        for i, layer in enumerate(self.layers):
            h = torch.relu(layer(h))
            if i == self.skip:
                h = torch.cat([x, h], -1)
        return self.d_T(h), self.d_R(h)
