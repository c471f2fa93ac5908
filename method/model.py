"""The D-Prism representation: primitives, bound Gaussians and the deformation (network or, for
the `deform=false` ablation, a learnable pose per primitive per training frame)."""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch
from torch import nn

from .config import ModelConfig
from .deformation import DeformNetwork
from .gaussians import BoundGaussians
from .primitives import Primitives
from .render import Camera, front_facing, render_gaussians, render_silhouette
from .rotation import matrix_to_rotation_6d, rotation_6d_to_matrix, se3_exp



@dataclass
class Posed:
    T: torch.Tensor  # [K, 3] observation-space translation
    rot6d: torch.Tensor  # [K, 6]
    dT: torch.Tensor  # [K, 3] T minus the canonical centre
    dR: torch.Tensor  # [K, 6] the network's rotation output
    vertices: torch.Tensor  # [K, V, 3] world vertices
    offsets: tuple[torch.Tensor, torch.Tensor] | None = None  # the network's (dT, dR) at t, as apply_offsets reads them


class DPrism(nn.Module):
    def __init__(self, cfg: ModelConfig, motion_range: np.ndarray, n_frames: int, rng: np.random.Generator):
        super().__init__()
        self.cfg = replace(cfg)  # a copy: adaptive control updates K here, not in the run configuration
        if cfg.gs_neighbours not in ("sphere", "shape"):
            raise ValueError(f"unknown D-Prism model.gs_neighbours {cfg.gs_neighbours!r} (sphere or shape)")
        self.prims = Primitives.random_init(cfg.n_primitives, motion_range, cfg.s_scene, rng, cfg.ico_level)
        self.gaussians = BoundGaussians(self.prims.faces, cfg.n_gs, cfg.n_primitives, cfg.sh_degree, rng, self.prims.ico_vertices)
        self.deform = DeformNetwork(cfg.net_depth, cfg.net_width, cfg.k_pos, cfg.k_time)
        self.inverse = DeformNetwork(cfg.net_depth, cfg.net_width, cfg.k_pos, cfg.k_time)
        self.n_frames = n_frames
        if not cfg.deform:
            self.frame_dT = nn.Parameter(torch.zeros(n_frames, cfg.n_primitives, 3))
            self.frame_dR = nn.Parameter(torch.zeros(n_frames, cfg.n_primitives, 6))

    def frame_index(self, t: float) -> int:
        return int(round(float(t) * (self.n_frames - 1)))

    def offsets(self, t: float) -> tuple[torch.Tensor, torch.Tensor]:
        """(dT [K, 3], dR [K, 6]) at time t."""
        if not self.cfg.deform:
            i = min(max(self.frame_index(t), 0), self.n_frames - 1)
            return self.frame_dT[i], self.frame_dR[i]
        # The network sees the canonical centres without gradient, as Deformable 3D Gaussians feeds
        # it (measured: door delta_0.10 0.917 -> 0.956, chest 0.514 -> 0.553; the centres then move
        # only by their own gradient, not by bending the network's input).
        T = self.prims.T.detach()
        return self.deform(T, torch.tensor(float(t), device=T.device))

    def apply_offsets(self, dT: torch.Tensor, dR: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(T [K, 3], rot6d [K, 6], T - canonical T) posed by the network's outputs. The paper's
        form: T + dT and the 6D vectors add, R + dR. `se3=True` (ours): (dR[:3], dT) is a twist
        and the primitive's pose is left-multiplied by its exponential, so a part that turns about a
        joint is one twist for all its primitives, and a primitive turns with its centre's orbit."""
        if self.cfg.se3:
            M = se3_exp(dR[:, :3], dT)
            T = torch.einsum("kij,kj->ki", M[:, :3, :3], self.prims.T) + M[:, :3, 3]
            rot6d = matrix_to_rotation_6d(M[:, :3, :3] @ rotation_6d_to_matrix(self.prims.rot6d))
            return T, rot6d, T - self.prims.T
        return self.prims.T + dT, self.prims.rot6d + dR, dT

    def pose_params(self, t: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(T [K, 3], rot6d [K, 6], dT [K, 3], dR) in observation space at t, without the meshes."""
        dT, dR = self.offsets(t)
        T, rot6d, dT_posed = self.apply_offsets(dT, dR)
        return T, rot6d, dT_posed, dR

    def pose(self, t: float) -> Posed:
        dT, dR = self.offsets(t)
        T, rot6d, moved = self.apply_offsets(dT, dR)
        return Posed(T, rot6d, moved, dR, self.prims.world_vertices(T, rot6d), (dT, dR))

    def inverse_offset(self, T_obs: torch.Tensor, t: float) -> torch.Tensor:
        """The inverse network's dT: canonical T = T_obs - dT_back."""
        return self.inverse(T_obs, torch.tensor(float(t), device=T_obs.device))[0]

    def primitive_poses(self, t: float) -> torch.Tensor:
        """Rigid primitive-to-world poses [K, 4, 4] at t."""
        posed = self.pose(t)
        M = torch.eye(4, device=posed.T.device).repeat(self.prims.n_primitives, 1, 1)
        M[:, :3, :3] = rotation_6d_to_matrix(posed.rot6d)
        M[:, :3, 3] = posed.T
        return M

    def render(self, cam: Camera, t: float, bg: torch.Tensor, refine: bool = False, backend: str = "torch",
               sigma: float = 1.0, with_mask: bool = True, posed: Posed | None = None):
        """-> dict(rgb [H, W, 3], alpha [H, W], mask [H, W] (soft silhouette), posed)."""
        posed = posed or self.pose(t)
        faces = self.prims.faces
        centres = self.gaussians.centres(posed.vertices, faces)
        covs = self.gaussians.covariances(centres, refine)
        opac = self.prims.opacity[self.gaussians.primitive]
        colours = self.gaussians.colours(centres, cam.centre)
        rgb, alpha = render_gaussians(centres, covs, opac, colours, cam, bg, backend)
        out = {"rgb": rgb, "alpha": alpha, "posed": posed, "centres": centres}
        if with_mask:
            K, V = posed.vertices.shape[:2]
            ks = torch.arange(K, device=faces.device)
            front = front_facing(posed.vertices.detach(), faces, cam.centre.to(faces.device)).reshape(-1)
            all_faces = (faces[None] + ks[:, None, None] * V).reshape(-1, 3)[front]
            group = ks.repeat_interleave(faces.shape[0])[front]
            out["mask"] = render_silhouette(posed.vertices.reshape(-1, 3), all_faces, group, self.prims.opacity, cam, sigma, backend)
        return out
