"""Camera conventions for the renderers: OpenGL c2w in, OpenCV-style w2c and pixel projection out."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

GL_TO_CV = np.diag([1.0, -1.0, -1.0, 1.0])


@dataclass
class Camera:
    """A pinhole view: w2c [4, 4] (OpenCV: x right, y down, z forward), fx, fy, cx, cy in pixels."""

    w2c: torch.Tensor
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    near: float = 0.05

    @classmethod
    def from_gl(cls, c2w_gl: np.ndarray, K: np.ndarray, width: int, height: int, scale: float = 1.0) -> "Camera":
        """From an OpenGL c2w and intrinsics K; `scale` resizes the image (K scales with it)."""
        w2c = np.linalg.inv(np.asarray(c2w_gl, dtype=np.float64) @ GL_TO_CV)
        return cls(torch.tensor(w2c, dtype=torch.float32), float(K[0, 0] * scale), float(K[1, 1] * scale),
                   float(K[0, 2] * scale), float(K[1, 2] * scale), int(round(width * scale)), int(round(height * scale)))

    @property
    def centre(self) -> torch.Tensor:
        R, t = self.w2c[:3, :3], self.w2c[:3, 3]
        return -R.T @ t

    def to_camera(self, x: torch.Tensor) -> torch.Tensor:
        return x @ self.w2c[:3, :3].T + self.w2c[:3, 3]

    def project(self, x_cam: torch.Tensor) -> torch.Tensor:
        """Pixel coordinates [..., 2] (pixel centres at i + 0.5) of camera-space points [..., 3]."""
        z = x_cam[..., 2:].clamp_min(1e-6)
        return torch.cat([self.fx * x_cam[..., :1] / z + self.cx, self.fy * x_cam[..., 1:2] / z + self.cy], -1)

    def pixel_centres(self) -> torch.Tensor:
        ys, xs = torch.meshgrid(torch.arange(self.height, dtype=torch.float32) + 0.5,
                                torch.arange(self.width, dtype=torch.float32) + 0.5, indexing="ij")
        return torch.stack([xs, ys], -1)  # [H, W, 2]
