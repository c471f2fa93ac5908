"""Training views of a sequence at the training resolution: white-background RGB, masks, cameras.

With `crop` > 0 each view is first cut to a square around its object mask (side = `crop` x the
largest mask extent over the split, the same for every view so the scale stays fixed), with the
intrinsics shifted to match: at a low training resolution the pixels go to the object instead of
the empty background. The masks are the training masks the method already fits (L_mask).

`silhouette_distance` holds, per training pixel centre, the distance (training pixels) from it to
the GT silhouette, measured on the full-resolution mask (0 inside). The soft silhouette is 1 inside
a primitive and exp(-d / sigma) outside, so the GT shape rendered with it is exp(-distance / sigma),
not the GT mask: against the mask itself the halo costs ~sigma pixels of area per pixel of outline,
and a shape that is thinner than the truth, or seen more edge-on, scores better than the truth
(door, 64 px, sigma 1: the GT mesh's loss 0.012, the trained leaf's 0.009 on frame 30).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from PIL import Image
from scipy import ndimage

from .render import Camera


@dataclass
class TrainingData:
    images: torch.Tensor  # [N, H, W, 3] on a white background
    masks: torch.Tensor  # [N, H, W]
    cameras: list[Camera]
    times: np.ndarray  # [N]
    motion_range: np.ndarray  # [2, 3]
    pixel_scale: float = 1.0  # training pixels per source pixel (renders of other views use it too)
    silhouette_distance: torch.Tensor | None = None  # [N, H, W] training pixels to the GT silhouette (0 inside)

    def mask_target(self, i: int, sigma: float | None) -> torch.Tensor:
        """L_mask's target for view i: the GT silhouette as the soft rasteriser draws it at width
        `sigma` (1 inside, exp(-distance / sigma) outside); the plain mask when sigma is None."""
        if sigma is None or self.silhouette_distance is None:
            return self.masks[i]
        return torch.exp(-self.silhouette_distance[i] / sigma)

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
        images, masks, cams, dists = [], [], [], []
        for i, arr in enumerate(rgbas):
            image = Image.fromarray(arr, "RGBA")
            box = boxes[i] if boxes is not None else (0, 0, sp.width, sp.height)
            dists.append(silhouette_distance(arr[..., 3] >= 128, box, size, scale))
            if boxes is not None:
                x0, y0, side = boxes[i]
                image = image.crop((x0, y0, x0 + side, y0 + side))  # outside the frame: transparent
            if image.size != size:
                image = image.resize(size, Image.Resampling.BOX)
            rgba = np.asarray(image, dtype=np.float32) / 255.0
            images.append(rgba[..., :3] * rgba[..., 3:] + (1 - rgba[..., 3:]))
            masks.append(rgba[..., 3])
            K = sp.K.copy()
            if boxes is not None:
                K[0, 2] -= boxes[i][0]
                K[1, 2] -= boxes[i][1]
            cams.append(Camera.from_gl(sp.c2w[i], K, size[0] / scale, size[1] / scale, scale))
        motion_range = seq.motion_range if seq.motion_range is not None else np.array([[-1.0] * 3, [1.0] * 3])
        return cls(torch.tensor(np.stack(images)), torch.tensor(np.stack(masks)), cams, sp.times.copy(), motion_range,
                   float(scale), torch.tensor(np.stack(dists), dtype=torch.float32))


def silhouette_distance(inside: np.ndarray, box: tuple, size: tuple[int, int], scale: float) -> np.ndarray:
    """Distance [H, W] in training pixels from each training pixel centre to the silhouette
    `inside` (a full-resolution boolean mask), 0 inside. `box` = (x0, y0, side or width[, height])
    is the source window the training image covers (beyond the image: outside the silhouette),
    `scale` training pixels per source pixel. The distance transform runs on that window at full
    resolution; half a source pixel is taken off for the edge between pixel centres."""
    x0, y0, bw = box[0], box[1], box[2]
    bh = box[3] if len(box) > 3 else bw
    window = np.zeros((bh, bw), dtype=bool)
    H, W = inside.shape
    ya, yb, xa, xb = max(y0, 0), min(y0 + bh, H), max(x0, 0), min(x0 + bw, W)
    if ya < yb and xa < xb:
        window[ya - y0:yb - y0, xa - x0:xb - x0] = inside[ya:yb, xa:xb]
    w, h = size
    if not window.any():
        return np.full((h, w), np.inf, dtype=np.float32)
    edt = ndimage.distance_transform_edt(~window)
    cols = np.clip(np.round((np.arange(w) + 0.5) / scale - 0.5).astype(int), 0, bw - 1)
    rows = np.clip(np.round((np.arange(h) + 0.5) / scale - 0.5).astype(int), 0, bh - 1)
    d = edt[np.ix_(rows, cols)]
    return (np.where(d > 0, np.maximum(d - 0.5, 0.0), 0.0) * scale).astype(np.float32)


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
