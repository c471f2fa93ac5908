"""Sequential pose tracking (ours, not in the paper): after the warm-up has fitted the canonical
primitives to the first frames, each training frame in time order gets its own rigid pose per
primitive, fitted by the image losses with the canonical shapes and colours frozen, starting from
the previous frame's pose moved on at the previous frame's velocity. Neighbouring primitives are
tied by a local-rigidity term. The deformation network is then fitted to the tracked poses
(`fit_network`) and the main stage refines it with the canonical poses kept fixed; with
`model.deform=false` the per-frame table takes them as they are. Measured
(docs/2026-12-19-thin-parts-and-tracking.md): it follows the sunglasses' temples, which no
untracked run does; the door's leaf it follows worse than the preset's main stage.

Why: from a frozen-network warm-up the image loss has no descent path to large part motions (the
cube's top layer settles on the 90-degree alias of its turn, the chest's lid stays shut;
docs/2026-12-18g). Frame to frame the motion is a few degrees, and the previous pose is a start
from which it is. This is the online scheme of Dynamic 3D Gaussians (Luiten et al., 3DV 2024:
constant-velocity initialisation, local rigidity and rotation similarity between neighbours),
applied to primitives instead of Gaussians.
"""
from __future__ import annotations

import numpy as np
import torch

from . import losses
from .model import Posed
from .rotation import axis_angle_to_matrix, matrix_to_rotation_6d, rotation_6d_to_matrix, so3_angle


def neighbour_pairs(T: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Each primitive's k nearest other primitives by centre distance: (a, b, weight) with
    weight = exp(-d^2 / (2 m^2)), m the median neighbour distance. T [K, 3]."""
    K = T.shape[0]
    k = min(k, K - 1)
    if k <= 0:
        empty = torch.zeros(0, dtype=torch.long)
        return empty, empty, torch.zeros(0)
    d = torch.cdist(T, T) + torch.eye(K) * 1e9
    dist, b = d.topk(k, largest=False)
    a = torch.arange(K).repeat_interleave(k)
    m = dist.median().clamp_min(1e-6)
    return a, b.reshape(-1), torch.exp(-dist.reshape(-1) ** 2 / (2 * m ** 2))


def rigidity_loss(T: torch.Tensor, R: torch.Tensor, T_prev: torch.Tensor, R_prev: torch.Tensor,
                  pairs: tuple[torch.Tensor, torch.Tensor, torch.Tensor]) -> torch.Tensor:
    """Local rigidity between neighbouring primitives (a, b) from one frame to the next:
    w_ab |R_a^T (T_b - T_a) - R_a'^T (T_b' - T_a')| (b's centre in a's frame keeps its place, scene
    units) + w_ab angle(R_a R_a'^T, R_b R_b'^T) (radians; the two turn alike), averaged over pairs.
    Primed: the previous frame. An L1 distance, so that a few pairs can break where parts part.
    T [K, 3], R [K, 3, 3] (x_world = R x_local + T)."""
    a, b, w = pairs
    if a.numel() == 0:
        return T.sum() * 0
    local = torch.einsum("nji,nj->ni", R[a], T[b] - T[a])
    local_prev = torch.einsum("nji,nj->ni", R_prev[a], T_prev[b] - T_prev[a])
    offset = (local - local_prev).norm(dim=-1)
    turn_a, turn_b = R[a] @ R_prev[a].transpose(-1, -2), R[b] @ R_prev[b].transpose(-1, -2)
    turn = so3_angle(turn_a @ turn_b.transpose(-1, -2))
    return (w * (offset + turn)).sum() / w.sum()


def _posed(model, T: torch.Tensor, R: torch.Tensor) -> Posed:
    rot6d = matrix_to_rotation_6d(R)
    p = model.prims
    return Posed(T, rot6d, T - p.T, rot6d - p.rot6d, p.world_vertices(T, rot6d))


def track_poses(model, data, cfg, bg: torch.Tensor, backend: str, progress=None, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Per training frame (in time order) and primitive, the tracked world pose: T [N, K, 3] and
    R [N, K, 3, 3], indexed like data.times. cfg: the DPrismConfig (train.track_* and the loss
    weights of L_gs, L_mask and L_range). Each iteration fits one frame drawn from the track_window frames on
    either side in time. The model's parameters are not changed."""
    t_cfg, l_cfg = cfg.train, cfg.loss
    p = model.prims
    with torch.no_grad():
        T0, R0 = p.T.detach().clone(), rotation_6d_to_matrix(p.rot6d.detach())
    pairs = neighbour_pairs(T0, t_cfg.track_neighbours)
    N, K = len(data.times), T0.shape[0]
    T_out, R_out = torch.empty(N, K, 3), torch.empty(N, K, 3, 3)
    order = np.argsort(np.asarray(data.times), kind="stable")
    T_prev, R_prev = T0, R0
    v_prev, w_prev = torch.zeros(K, 3), torch.zeros(K, 3)
    rng = np.random.default_rng(seed)
    box = torch.tensor(np.asarray(data.motion_range), dtype=torch.float32)
    h = t_cfg.track_window
    for n, i in enumerate(order):
        v = torch.nn.Parameter(v_prev.clone())
        w = torch.nn.Parameter(w_prev.clone())
        opt = torch.optim.Adam([{"params": [v], "lr": t_cfg.track_lr}, {"params": [w], "lr": t_cfg.track_lr_rotation}])
        # the frames next in time see the object from other views: with them a pose cannot slide
        # along one camera's rays unseen
        near = order[max(n - h, 0):n + h + 1]
        for _ in range(t_cfg.track_iters):
            j = int(near[rng.integers(len(near))])
            T, R = T_prev + v, axis_angle_to_matrix(w) @ R_prev
            out = model.render(data.cameras[j], float(data.times[j]), bg, backend=backend,
                               sigma=l_cfg.silhouette_sigma, posed=_posed(model, T, R))
            loss = (losses.loss_gs(out["rgb"], data.images[j], l_cfg.ssim) + l_cfg.mask * losses.loss_mask(out["mask"], data.masks[j])
                    + t_cfg.track_rigid * rigidity_loss(T, R, T_prev, R_prev, pairs))
            if l_cfg.range > 0:
                loss = loss + l_cfg.range * losses.loss_range(T, box, l_cfg.range_pad)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        with torch.no_grad():
            T_new, R_new = T_prev + v, axis_angle_to_matrix(w) @ R_prev
            T_out[i], R_out[i] = T_new, R_new
            v_prev, w_prev = v.detach() * t_cfg.track_velocity, w.detach() * t_cfg.track_velocity
            T_prev, R_prev = T_new, R_new
        if progress is not None:
            progress(n)
    return T_out, R_out


def fit_network(model, times: np.ndarray, T: torch.Tensor, R: torch.Tensor, iters: int, lr: float,
                seed: int = 0, batch_frames: int = 32) -> float:
    """Fit the deformation network (and its inverse) to tracked poses T [N, K, 3], R [N, K, 3, 3]:
    mean squared error of dT = T - T_canonical and dR = 6D(R) - 6D_canonical, `iters` Adam steps
    on `batch_frames` random frames each. Returns the mean |dT| error over all frames after the
    fit (scene units)."""
    p = model.prims
    with torch.no_grad():
        Tc, rc = p.T.detach(), p.rot6d.detach()
        goal_T = T - Tc[None]  # [N, K, 3]
        goal_R = matrix_to_rotation_6d(R) - rc[None]
    ts = torch.tensor(np.asarray(times), dtype=torch.float32)
    N, K = T.shape[:2]
    params = list(model.deform.parameters()) + list(model.inverse.parameters())
    for q in params:
        q.requires_grad_(True)
    opt = torch.optim.Adam(params, lr=lr)
    gen = torch.Generator().manual_seed(seed)

    def inputs(frames):
        n = len(frames)
        return Tc[None].expand(n, K, 3).reshape(-1, 3), ts[frames][:, None, None].expand(n, K, 1).reshape(-1, 1)

    for _ in range(iters):
        frames = torch.randperm(N, generator=gen)[:batch_frames]
        x_T, x_t = inputs(frames)
        g_T, g_R = goal_T[frames].reshape(-1, 3), goal_R[frames].reshape(-1, 6)
        dT, dR = model.deform(x_T, x_t)
        back = model.inverse(x_T + g_T, x_t)[0]
        loss = (dT - g_T).pow(2).mean() + (dR - g_R).pow(2).mean() + (back - g_T).pow(2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    with torch.no_grad():
        x_T, x_t = inputs(torch.arange(N))
        return float((model.deform(x_T, x_t)[0] - goal_T.reshape(-1, 3)).norm(dim=-1).mean())
