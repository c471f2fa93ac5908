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
from .render import Camera, front_facing, render_gaussians, render_view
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

    def offsets_at(self, times: list[float]) -> tuple[torch.Tensor, torch.Tensor]:
        """(dT [n, K, 3], dR [n, K, 6]) at n times, from one pass of the network over n K rows
        (the same numbers as n calls of `offsets`, to float rounding, for a third of the calls)."""
        if not self.cfg.deform:
            return tuple(torch.stack(o) for o in zip(*(self.offsets(t) for t in times)))
        T = self.prims.T.detach()
        n, K = len(times), T.shape[0]
        t = torch.tensor(times, dtype=T.dtype, device=T.device).repeat_interleave(K)[:, None]
        dT, dR = self.deform(T.repeat(n, 1), t)
        return dT.reshape(n, K, 3), dR.reshape(n, K, 6)

    def apply_offsets(self, dT: torch.Tensor, dR: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(T [..., K, 3], rot6d [..., K, 6], T - canonical T) posed by the network's outputs (any
        leading dimensions, e.g. times). The paper's
        form: T + dT and the 6D vectors add, R + dR. `se3=True` (ours): (dR[:3], dT) is a twist
        and the primitive's pose is left-multiplied by its exponential, so a part that turns about a
        joint is one twist for all its primitives, and a primitive turns with its centre's orbit."""
        if self.cfg.se3:
            M = se3_exp(dR[..., :3], dT)
            T = torch.einsum("...kij,kj->...ki", M[..., :3, :3], self.prims.T) + M[..., :3, 3]
            rot6d = matrix_to_rotation_6d(M[..., :3, :3] @ rotation_6d_to_matrix(self.prims.rot6d))
            return T, rot6d, T - self.prims.T
        return self.prims.T + dT, self.prims.rot6d + dR, dT

    def posed_window(self, times: list[float], at: int) -> tuple[Posed, torch.Tensor, torch.Tensor]:
        """(the pose at times[at] with its meshes, rot6d [n, K, 6] and T - canonical T [n, K, 3] at
        every time), from one network pass and one batched exponential over all n times."""
        dT, dR = self.offsets_at(times)
        T, rot6d, moved = self.apply_offsets(dT, dR)
        posed = Posed(T[at], rot6d[at], moved[at], dR[at], self.prims.world_vertices(T[at], rot6d[at]), (dT[at], dR[at]))
        return posed, rot6d, moved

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
        faces, g = self.prims.faces, self.gaussians
        centres = g.centres(posed.vertices, faces)
        opac = self.prims.opacity[g.primitive]
        out = {"posed": posed, "centres": centres}
        if backend == "cpp" and with_mask and not refine and g.sh_degree <= 1 and not centres.is_cuda:
            # the compiled path: frames, covariances, colours and projection in one call, then
            # both renderers in another (the same outputs as the branch below, to float rounding)
            from .render import cpu_ext
            projected = cpu_ext.project_bound_gaussians_cpp(centres, g.neighbours, g.sh, opac, cam)
            vertices, all_faces, group = self._front_faces(posed, cam)
            out["rgb"], out["alpha"], out["mask"] = cpu_ext.render_view_cpp(projected, bg, vertices, all_faces, group,
                                                                            self.prims.opacity, cam, sigma)
            return out
        covs = g.covariances(centres, refine)
        colours = g.colours(centres, cam.centre)
        if not with_mask:
            out["rgb"], out["alpha"] = render_gaussians(centres, covs, opac, colours, cam, bg, backend)
            return out
        vertices, all_faces, group = self._front_faces(posed, cam)
        out["rgb"], out["alpha"], out["mask"] = render_view(centres, covs, opac, colours, bg, vertices, all_faces, group,
                                                            self.prims.opacity, cam, sigma, backend)
        return out

    def _front_faces(self, posed: Posed, cam: Camera) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(vertices [K V, 3], the faces that face the camera [F', 3], their primitive [F'])."""
        faces = self.prims.faces
        K, V = posed.vertices.shape[:2]
        ks = torch.arange(K, device=faces.device)
        front = front_facing(posed.vertices.detach(), faces, cam.centre.to(faces.device)).reshape(-1)
        all_faces = (faces[None] + ks[:, None, None] * V).reshape(-1, 3)[front]
        return posed.vertices.reshape(-1, 3), all_faces, ks.repeat_interleave(faces.shape[0])[front]
