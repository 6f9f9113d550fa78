"""Noise-weighted smoothing of absolute-phase (projector-coordinate) maps.

Normalised convolution with weights 1/σ²: each pixel becomes the
inverse-variance weighted Gaussian mean of its neighbours, and its σ the
standard deviation of that weighted mean. Invalid (NaN) pixels do not
contribute and stay NaN.
"""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

F32 = npt.NDArray[np.float32]


def _gauss(sigma_px: float) -> npt.NDArray[np.float64]:
    r = max(1, int(np.ceil(3.0 * sigma_px)))
    x = np.arange(-r, r + 1, dtype=np.float64)
    k = np.exp(-0.5 * (x / sigma_px) ** 2)
    return np.asarray(k / k.sum())


def smooth_weighted(values: F32, sigma: F32, *, sigma_px: float) -> tuple[F32, F32]:
    """Inverse-variance weighted Gaussian smoothing.

    Parameters
    ----------
    values : (H, W) float32, NaN = invalid
    sigma : (H, W) float32, 1-σ noise of ``values`` (same unit)
    sigma_px : Gaussian standard deviation, pixels (0 returns the input)

    Returns
    -------
    smoothed : (H, W) float32, NaN where the input was NaN
    sigma_out : (H, W) float32, σ of the weighted mean
    """
    if sigma_px <= 0:
        return values.copy(), sigma.copy()
    ok = np.isfinite(values) & np.isfinite(sigma) & (sigma > 0)
    w = np.where(ok, 1.0 / np.maximum(sigma, 1e-12) ** 2, 0.0).astype(np.float32)
    v = np.where(ok, values, 0.0).astype(np.float32)
    k = _gauss(sigma_px)
    k2 = k * k
    # Subtract a local reference first: projector coordinates are large, float32 sums lose bits.
    ref = np.float32(np.nanmedian(values[ok])) if ok.any() else np.float32(0.0)
    v = np.where(ok, v - ref, 0.0).astype(np.float32)
    num = cv2.sepFilter2D(w * v, cv2.CV_32F, k, k, borderType=cv2.BORDER_CONSTANT)
    den = cv2.sepFilter2D(w, cv2.CV_32F, k, k, borderType=cv2.BORDER_CONSTANT)
    den2 = cv2.sepFilter2D(w, cv2.CV_32F, k2, k2, borderType=cv2.BORDER_CONSTANT)
    den = np.maximum(den, np.float32(1e-30))
    out = np.where(ok, num / den + ref, np.float32(np.nan)).astype(np.float32)
    sig = np.where(ok, np.sqrt(den2) / den, np.float32(np.nan)).astype(np.float32)
    return out, sig
