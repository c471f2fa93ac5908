"""Rendering metrics on [0, 1] RGB images [H, W, 3]."""
from __future__ import annotations

import numpy as np
from skimage.metrics import structural_similarity


MSE_FLOOR = 1e-10  # PSNR is capped at 100 dB so that identical images give a finite number


def psnr(pred: np.ndarray, gt: np.ndarray) -> float:
    """PSNR = 10 log10(1 / max(MSE, 1e-10)) in dB for images in [0, 1] (higher is better;
    identical images give the cap, 100 dB)."""
    mse = float(np.mean((np.asarray(pred, np.float64) - np.asarray(gt, np.float64)) ** 2))
    return float(10 * np.log10(1.0 / max(mse, MSE_FLOOR)))


def ssim(pred: np.ndarray, gt: np.ndarray) -> float:
    """SSIM (Wang et al. 2004): 11-tap Gaussian window, sigma 1.5, k1 0.01, k2 0.03, data range 1,
    mean over pixels and channels (higher is better; 1 when equal). scikit-image's implementation
    with its Gaussian-weights settings (truncate 3.5 -> radius 5 -> 11 taps)."""
    return float(structural_similarity(np.asarray(pred, np.float64), np.asarray(gt, np.float64),
                                       gaussian_weights=True, sigma=1.5, use_sample_covariance=False,
                                       K1=0.01, K2=0.03, data_range=1.0, channel_axis=-1))
