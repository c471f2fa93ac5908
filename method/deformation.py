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


def live_unit_masks(net: DeformNetwork, T: torch.Tensor, times: torch.Tensor) -> list[torch.Tensor]:
    """Per hidden layer, which units are positive for at least one (primitive centre, time) input."""
    live = [torch.zeros(layer.out_features, dtype=torch.bool, device=T.device) for layer in net.layers]

    def hook(i):
        def record(_module, _inputs, out):  # returns None: a forward hook's value would replace the output
            live[i] |= (out > 0).any(0)
        return record

    handles = [layer.register_forward_hook(hook(i)) for i, layer in enumerate(net.layers)]
    try:
        with torch.no_grad():
            for t in times:
                net(T, t)
    finally:
        for h in handles:
            h.remove()
    return live


def _consumers(net: DeformNetwork, i: int) -> list[tuple[nn.Linear, int]]:
    """The linear layers that read hidden layer i, with the column where its units start."""
    if i == len(net.layers) - 1:
        return [(net.d_T, 0), (net.d_R, 0)]
    in_ch = net.layers[0].in_features
    return [(net.layers[i + 1], in_ch if i == net.skip else 0)]


def recycle_dead_units(net: DeformNetwork, dead: list[torch.Tensor],
                       optimizer: torch.optim.Optimizer | None, generator: torch.Generator) -> int:
    """ReDo (Sokar et al., ICML 2023, "The dormant neuron phenomenon"): every hidden unit marked in
    `dead` (per layer, e.g. the complement of live_unit_masks) gets fresh incoming weights (nn.Linear's default
    U(-1/sqrt(fan_in), 1/sqrt(fan_in))) and zero outgoing weights, so the network's output is
    unchanged at the moment of the reset; Adam's moments of the touched entries are zeroed.
    Returns the number of units recycled."""
    state = optimizer.state if optimizer is not None else {}

    def clear(param: torch.Tensor, index) -> None:
        for key in ("exp_avg", "exp_avg_sq"):
            if key in state.get(param, {}):
                state[param][key][index] = 0

    with torch.no_grad():
        for i, layer in enumerate(net.layers):
            rows = dead[i].nonzero().flatten()
            if rows.numel() == 0:
                continue
            bound = 1.0 / layer.in_features ** 0.5
            fresh = torch.rand((rows.numel(), layer.in_features + 1), generator=generator) * 2 - 1
            layer.weight[rows] = bound * fresh[:, :-1].to(layer.weight)
            layer.bias[rows] = bound * fresh[:, -1].to(layer.bias)
            clear(layer.weight, rows)
            clear(layer.bias, rows)
            for consumer, start in _consumers(net, i):
                consumer.weight[:, start + rows] = 0
                clear(consumer.weight, (slice(None), start + rows))
    return int(sum(int(d.sum()) for d in dead))
