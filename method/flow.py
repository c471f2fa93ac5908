"""Optical flow between training views, the 2D motion signal of D-Prism's L_flow (ours, not in the
paper). OpenCV's DIS flow on views a few frames apart in time, kept only where it is forward-backward
consistent and on the object in both views, then area-averaged to the training resolution.

Flow is in training pixels of the first view's (cropped) image: x_b ~ x_a + flow_ab(x_a).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch


@dataclass
class PairFlows:
    """Flow from each frame to its partner `gap` frames later in time (negative: earlier)."""

    partner: dict[int, np.ndarray]  # gap -> [N] partner frame index (-1: none)
    flow: dict[int, torch.Tensor]  # gap -> [N, h, w, 2] training pixels
    valid: dict[int, torch.Tensor]  # gap -> [N, h, w] 1 where the flow is trusted

    @property
    def gaps(self) -> list[int]:
        return sorted(self.partner)


def _grey(image: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """uint8 grey image; with the mask, the white background is replaced by black (light parts
    such as the door's frame keep an edge against it)."""
    if mask is not None:
        m = mask[..., None]
        image = np.clip((image - (1 - m)) / np.maximum(m, 1e-6), 0, 1) * m
    return cv2.cvtColor(np.round(np.clip(image, 0, 1) * 255).astype(np.uint8), cv2.COLOR_RGB2GRAY)


def dis_flow(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dense flow [H, W, 2] (pixels) from grey image a to b: DIS, `medium` preset refined to the
    finest scale (8 px patches, stride 2, 10 variational iterations)."""
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    dis.setPatchSize(8)
    dis.setPatchStride(2)
    dis.setFinestScale(0)
    dis.setVariationalRefinementIterations(10)
    return dis.calc(a, b, None)


def consistent(forward: np.ndarray, backward: np.ndarray, mask_a: np.ndarray, mask_b: np.ndarray,
               tol: float = 0.5, rel: float = 0.05) -> np.ndarray:
    """Pixels of view a whose flow comes back to itself (|f(x) + b(x + f(x))| < tol + rel (|f| + |b|),
    Sundaram et al.'s check) and lands on the object in view b, with x on the object in view a."""
    h, w = forward.shape[:2]
    gx, gy = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    mx, my = gx + forward[..., 0], gy + forward[..., 1]
    back = cv2.remap(backward, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=(1e6, 1e6))
    lands = cv2.remap(mask_b.astype(np.float32), mx, my, cv2.INTER_LINEAR, borderValue=0.0)
    err = np.linalg.norm(forward + back, axis=-1)
    bound = tol + rel * (np.linalg.norm(forward, axis=-1) + np.linalg.norm(back, axis=-1))
    return (err < bound) & (mask_a > 0.5) & (lands > 0.5)


def pair_flows(images: torch.Tensor, masks: torch.Tensor, times: np.ndarray, gaps: list[int],
               out_size: tuple[int, int], progress=None) -> PairFlows:
    """Flows for every frame and gap. images [N, H, W, 3], masks [N, H, W] at the flow resolution
    (>= the training one); out_size (w, h) the training resolution the flows are averaged down to."""
    order = np.argsort(times, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    grey = [_grey(im.numpy(), mk.numpy()) for im, mk in zip(images, masks)]
    m = masks.numpy()
    H, W = m.shape[1:]
    sx, sy = out_size[0] / W, out_size[1] / H
    partner, flows, valids = {}, {}, {}
    cache: dict[tuple[int, int], np.ndarray] = {}

    def flow(a, b):
        if (a, b) not in cache:
            cache[(a, b)] = dis_flow(grey[a], grey[b])
        return cache[(a, b)]

    pairs = [(g, i) for g in gaps for i in range(len(order))]
    for g, i in (progress(pairs) if progress else pairs):
        if g not in partner:
            partner[g] = np.full(len(order), -1)
            flows[g] = np.zeros((len(order), out_size[1], out_size[0], 2), np.float32)
            valids[g] = np.zeros((len(order), out_size[1], out_size[0]), np.float32)
        r = rank[i] + g
        if not 0 <= r < len(order):
            continue
        j = int(order[r])
        f, b = flow(i, j), flow(j, i)
        ok = consistent(f, b, m[i], m[j]).astype(np.float32)
        share = cv2.resize(ok, out_size, interpolation=cv2.INTER_AREA)
        mean = cv2.resize(f * ok[..., None], out_size, interpolation=cv2.INTER_AREA) / np.maximum(share, 1e-6)[..., None]
        partner[g][i] = j
        flows[g][i] = mean * np.array([sx, sy], np.float32)
        valids[g][i] = (share > 0.5).astype(np.float32)
    return PairFlows(partner, {g: torch.tensor(v) for g, v in flows.items()},
                     {g: torch.tensor(v) for g, v in valids.items()})


def training_flows(sequence, data, resolution: int, crop: float, gap: int, progress: bool = True) -> PairFlows:
    """PairFlows for TrainingData `data` (gaps -gap and +gap), computed on the same crops at
    `resolution` (at least the training one)."""
    from tqdm import tqdm

    from .data import TrainingData

    hi = TrainingData.from_sequence(sequence, max(resolution, data.images.shape[2]), crop=crop)
    bar = (lambda it: tqdm(it, desc="optical flow", leave=False)) if progress else None
    return pair_flows(hi.images, hi.masks, data.times, [-gap, gap], (data.images.shape[2], data.images.shape[1]), bar)
