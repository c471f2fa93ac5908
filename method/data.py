"""Training views of a sequence at the training resolution: white-background RGB, masks, cameras."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from PIL import Image

from .render import Camera


@dataclass
class TrainingData:
    images: torch.Tensor  # [N, H, W, 3] on a white background
    masks: torch.Tensor  # [N, H, W]
    cameras: list[Camera]
    times: np.ndarray  # [N]
    motion_range: np.ndarray  # [2, 3]

    @classmethod
    def from_sequence(cls, seq, resolution: int, split: str = "train") -> "TrainingData":
        sp = seq.splits[split]
        scale = resolution / sp.width
        images, masks = [], []
        for i in range(len(sp)):
            rgba = Image.fromarray(np.round(sp.rgba(i) * 255).astype(np.uint8), "RGBA")
            if rgba.size != (round(sp.width * scale), round(sp.height * scale)):
                rgba = rgba.resize((round(sp.width * scale), round(sp.height * scale)), Image.Resampling.BOX)
            arr = np.asarray(rgba, dtype=np.float32) / 255.0
            images.append(arr[..., :3] * arr[..., 3:] + (1 - arr[..., 3:]))
            masks.append(arr[..., 3])
        cams = [Camera.from_gl(sp.c2w[i], sp.K, sp.width, sp.height, scale) for i in range(len(sp))]
        motion_range = seq.motion_range if seq.motion_range is not None else np.array([[-1.0] * 3, [1.0] * 3])
        return cls(torch.tensor(np.stack(images)), torch.tensor(np.stack(masks)), cams, sp.times.copy(), motion_range)
