"""Training views of a sequence at the training resolution: white-background RGB, masks, cameras.

With `crop` > 0 each view is first cut to a square around its object mask (side = `crop` x the
largest mask extent over the split, the same for every view so the scale stays fixed), with the
intrinsics shifted to match: at a low training resolution the pixels go to the object instead of
the empty background. The masks are the training masks the method already fits (L_mask).
"""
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
    pixel_scale: float = 1.0  # training pixels per source pixel (renders of other views use it too)

    @classmethod
    def from_sequence(cls, seq, resolution: int, split: str = "train", crop: float = 0.0) -> "TrainingData":
        sp = seq.splits[split]
        rgbas = [np.round(sp.rgba(i) * 255).astype(np.uint8) for i in range(len(sp))]
        boxes = crop_boxes([a[..., 3] > 0 for a in rgbas], crop) if crop > 0 else None
        if boxes is not None:  # one side for every view
            scale, size = resolution / boxes[0][2], (resolution, resolution)
        else:
            scale = resolution / sp.width
            size = (round(sp.width * scale), round(sp.height * scale))
        images, masks, cams = [], [], []
        for i, arr in enumerate(rgbas):
            image = Image.fromarray(arr, "RGBA")
            if boxes is not None:
                x0, y0, side = boxes[i]
                image = image.crop((x0, y0, x0 + side, y0 + side))  # outside the frame: transparent
            if image.size != size:
                image = image.resize(size, Image.Resampling.BOX)
            rgba = np.asarray(image, dtype=np.float32) / 255.0
            images.append(rgba[..., :3] * rgba[..., 3:] + (1 - rgba[..., 3:]))
            masks.append(rgba[..., 3])
            K = sp.intrinsics.copy()
            if boxes is not None:
                K[0, 2] -= boxes[i][0]
                K[1, 2] -= boxes[i][1]
            cams.append(Camera.from_gl(sp.c2w[i], K, size[0] / scale, size[1] / scale, scale))
        motion_range = seq.motion_range if seq.motion_range is not None else np.array([[-1.0] * 3, [1.0] * 3])
        return cls(torch.tensor(np.stack(images)), torch.tensor(np.stack(masks)), cams, sp.times.copy(), motion_range,
                   float(scale))


def crop_boxes(masks: list[np.ndarray], crop: float) -> list[tuple[int, int, int]]:
    """(x0, y0, side) per view: squares of one side (crop x the largest mask extent) centred on
    each mask's bounding box; a view with an empty mask keeps the image centre."""
    extents, centres = [], []
    for m in masks:
        ys, xs = np.nonzero(m)
        if len(xs) == 0:
            centres.append((m.shape[1] / 2, m.shape[0] / 2))
            continue
        extents.append(max(xs.max() + 1 - xs.min(), ys.max() + 1 - ys.min()))
        centres.append(((xs.min() + xs.max() + 1) / 2, (ys.min() + ys.max() + 1) / 2))
    side = int(np.ceil(crop * max(extents, default=max(masks[0].shape))))
    return [(int(np.floor(cx - side / 2)), int(np.floor(cy - side / 2)), side) for cx, cy in centres]
