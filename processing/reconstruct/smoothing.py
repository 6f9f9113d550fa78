"""Noise-weighted smoothing: absolute-phase (projector-coordinate) maps, and height maps.

Normalised convolution with weights 1/σ²: each pixel becomes the
inverse-variance weighted Gaussian mean of its neighbours, and its σ the
standard deviation of that weighted mean. Invalid (NaN) pixels do not
contribute and stay NaN.
"""

from __future__ import annotations

from typing import Any, TypeVar

import cv2
import numpy as np
import numpy.typing as npt

from processing.reconstruct.jit import kernel
from processing.reconstruct.threads import run_strips

F32 = npt.NDArray[np.float32]
_A = TypeVar("_A", npt.NDArray[np.float32], npt.NDArray[np.bool_])


def _gauss(sigma_px: float) -> npt.NDArray[np.float64]:
    r = max(1, int(np.ceil(3.0 * sigma_px)))
    x = np.arange(-r, r + 1, dtype=np.float64)
    k = np.exp(-0.5 * (x / sigma_px) ** 2)
    return np.asarray(k / k.sum())


_NAN_OR_ZERO = np.array([np.nan, 0.0], np.float32)


def keep_or_nan(x: F32, keep: npt.NDArray[np.bool_]) -> F32:
    """``np.where(keep, x, NaN)`` for float32 ``x`` (no −0.0 in it): the same bytes, no branches.

    ``x + (0 or NaN)`` from a two-entry table: np.where's branches stall on a speckled
    mask (dark, noisy areas), 4 times slower than this on a full-resolution map.
    """
    out = _NAN_OR_ZERO[keep.view(np.uint8)]
    out += x
    return out


def exact_median(x: F32, *, sample: int = 20001) -> np.float32:
    """``np.nanmedian`` of a 1-D float32 array without NaN (the same value), partially sorted.

    A strided sample brackets the median; only the values inside the bracket are
    partitioned (``np.median`` partitions them all: 0.4 s on a full-resolution map).
    Falls back to ``np.median`` when the bracket misses.
    """
    n = x.size
    if n <= 4 * sample:
        return np.float32(np.nanmedian(x))
    lo, hi = np.quantile(x[:: n // sample], [0.45, 0.55])
    below = int(np.count_nonzero(x < lo))
    inside = x[(x >= lo) & (x <= hi)]
    ks = [n // 2] if n % 2 else [n // 2 - 1, n // 2]
    if not all(below <= k < below + inside.size for k in ks):
        return np.float32(np.nanmedian(x))
    ks = [k - below for k in ks]
    # The middle one or two order statistics, averaged as np.median does (in x's dtype).
    return np.float32(np.mean(np.partition(inside, ks)[ks]))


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
    ok = np.empty(values.shape, bool)
    w = np.empty(values.shape, np.float32)
    _weights_kernel(values, sigma, ok, w)
    k = _gauss(sigma_px)
    k2 = k * k
    # Subtract a local reference first: projector coordinates are large, float32 sums lose bits.
    ref = np.float32(exact_median(values[ok])) if ok.any() else np.float32(0.0)
    v = np.empty_like(w)
    _weighted_values_kernel(values, ok, w, ref, v)
    num: F32 = np.asarray(
        cv2.sepFilter2D(v, cv2.CV_32F, k, k, borderType=cv2.BORDER_CONSTANT), np.float32
    )
    del v
    den: F32 = np.asarray(
        cv2.sepFilter2D(w, cv2.CV_32F, k, k, borderType=cv2.BORDER_CONSTANT), np.float32
    )
    den2: F32 = np.asarray(
        cv2.sepFilter2D(w, cv2.CV_32F, k2, k2, borderType=cv2.BORDER_CONSTANT), np.float32
    )
    del w
    _normalise_kernel(num, den, den2, ok, ref)  # in place: num the mean, den2 its σ
    return num, den2


@kernel
def _weights_kernel(values: Any, sigma: Any, ok: Any, w: Any) -> None:
    """ok: value and σ finite, σ > 0; w = 1 / max(σ, 1e-12)² there, else 0 (float32)."""
    floor = np.float32(1e-12)
    one = np.float32(1.0)
    for r in range(values.shape[0]):
        for c in range(values.shape[1]):
            x, s = values[r, c], sigma[r, c]
            good = np.isfinite(x) & np.isfinite(s) & (s > 0)
            m = max(s, floor)
            ok[r, c] = good
            w[r, c] = one / (m * m) if good else np.float32(0.0)


@kernel
def _weighted_values_kernel(values: Any, ok: Any, w: Any, ref: np.float32, v: Any) -> None:
    """v = (value − ref) w where ok, else 0 (float32)."""
    for r in range(values.shape[0]):
        for c in range(values.shape[1]):
            d = (values[r, c] - ref) if ok[r, c] else np.float32(0.0)
            v[r, c] = d * w[r, c]


@kernel
def _normalise_kernel(num: Any, den: Any, den2: Any, ok: Any, ref: np.float32) -> None:
    """num ← num / max(den, 1e-30) + ref, den2 ← √den2 / max(den, 1e-30), NaN where not ok."""
    floor = np.float32(1e-30)
    nan = np.float32(np.nan)
    for r in range(num.shape[0]):
        for c in range(num.shape[1]):
            d = max(den[r, c], floor)
            good = ok[r, c]
            mean = num[r, c] / d + ref
            sig = np.sqrt(den2[r, c]) / d
            num[r, c] = mean if good else nan
            den2[r, c] = sig if good else nan


#: Correlation of the height noise of grid cells one apart (along a row or a column):
#: bilinear resampling of independent camera pixels at about one camera pixel per cell
#: makes neighbours share pixels (mean over sub-pixel offsets of f(1-f) / ((1-f)² + f²)).
GRID_NEIGHBOUR_CORRELATION = 0.25


def smoothed_neighbour_correlation(sigma_px: float) -> float:
    """Correlation of independent pixels' noise one pixel apart after a Gaussian of σ px.

    exp(−1 / (4 σ²)); 0 without smoothing (σ ≤ 0).
    """
    return float(np.exp(-1.0 / (4.0 * sigma_px**2))) if sigma_px > 0 else 0.0


def grid_neighbour_correlation(noise_smoothing_px: float) -> float:
    """Correlation of adjacent grid cells' height noise after phase smoothing of σ px.

    Gaussian smoothing of independent pixels with σ correlates pixels one apart by
    exp(−1 / (4 σ²)) (0.89 at the default 1.5 px); the bilinear resampling alone gives
    ``GRID_NEIGHBOUR_CORRELATION``; the larger of the two (one grid cell ≈ one camera
    pixel at every preset).
    """
    return max(GRID_NEIGHBOUR_CORRELATION, smoothed_neighbour_correlation(noise_smoothing_px))


def denoise_height(
    z_um: F32,
    sigma_um: F32,
    valid: npt.NDArray[np.bool_],
    *,
    sigma_px: float,
    cliff_sigmas: float = 3.0,
    neighbour_correlation: float = GRID_NEIGHBOUR_CORRELATION,
    above_um: float = 0.0,
    block_rows: int = 64,
    threads: int = 1,
) -> tuple[F32, F32]:
    """Edge-preserving, inverse-variance weighted 3 × 3 mean of a height map.

    Each valid pixel becomes the weighted mean of itself and its valid
    8-neighbours, weights ``g(d) / σ_j²`` (``g`` a Gaussian of ``sigma_px``
    cells). A neighbour whose height differs by more than ``cliff_sigmas`` ×
    √(σ_i² + σ_j²) is left out: a cliff or a step above the noise is never
    smoothed across; a linear slope loses its neighbours in symmetric pairs, so
    it is not biased.

    Parameters
    ----------
    z_um : (rows, cols) float32, heights, µm (rows along +y, columns along +x)
    sigma_um : (rows, cols) float32, 1-σ height noise, µm (NaN where not valid)
    valid : (rows, cols) bool, measured pixels (others are neither changed nor used)
    sigma_px : Gaussian σ of the spatial weights, grid cells (≤ 0 returns copies)
    cliff_sigmas : neighbours further than this many σ of the difference are left out
    neighbour_correlation : correlation ρ₁ of the input noise of adjacent cells, for the
        output σ (``grid_neighbour_correlation``); cells (dr, dc) apart correlate by
        ρ₁^(dr² + dc²), as Gaussian-smoothed noise does
    above_um : only pixels whose σ exceeds this change (0: every valid pixel); the
        others keep their value and σ, and still serve as neighbours, so a well-measured
        pixel keeps its lateral resolution
    block_rows, threads : rows per strip, strips worked on at once (same result)

    Returns
    -------
    z : (rows, cols) float32, denoised where valid (and σ > ``above_um``), else the input
    sigma : (rows, cols) float32, σ of the weighted mean with the correlation above
    """
    if sigma_px <= 0:
        return z_um.copy(), sigma_um.copy()
    ok = valid & np.isfinite(z_um) & np.isfinite(sigma_um) & (sigma_um > 0)
    zp = np.pad(np.where(ok, z_um, 0.0).astype(np.float32), 1)
    sp = np.pad(np.where(ok, sigma_um, 1.0).astype(np.float32), 1, constant_values=1.0)
    okp = np.pad(ok, 1)
    change = ok & (sigma_um > np.float32(above_um))
    z_out = z_um.astype(np.float32, copy=True)
    s_out = sigma_um.astype(np.float32, copy=True)
    offsets = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1)]
    rho1 = np.float32(neighbour_correlation)
    # Gaussian correlation: ρ(dr, dc) = ρ₁^(dr² + dc²) (0.64 two cells apart after 1.5 px
    # phase smoothing; ~0 for bilinear resampling alone); negligible pairs are skipped.
    pairs = []
    for i, (ar, ac) in enumerate(offsets):
        for j in range(i, len(offsets)):
            br, bc = offsets[j]
            d2 = (ar - br) ** 2 + (ac - bc) ** 2
            rho = float(rho1**d2)
            if rho >= 1e-3:
                pairs.append((i, j, np.float32(rho if d2 == 0 else 2.0 * rho)))
    cols = z_um.shape[1]
    wp = cols + 2
    zf, sf, okf = zp.reshape(-1), sp.reshape(-1), okp.reshape(-1)
    z_flat, s_flat = z_out.reshape(-1), s_out.reshape(-1)

    def strip(r0: int) -> None:
        # Only the pixels that change, packed (their neighbours gathered by flat index):
        # the same arithmetic per pixel, on the ~30 % of a tile with σ above the threshold.
        r1 = min(z_um.shape[0], r0 + block_rows)
        f = np.flatnonzero(change[r0:r1])
        if f.size == 0:
            return
        rr, cc = np.divmod(f, cols)
        centre = (rr + (r0 + 1)) * wp + (cc + 1)  # in the padded maps
        del rr, cc
        z0, s0 = zf[centre], sf[centre]
        total = np.zeros(f.size, np.float32)
        num = np.zeros(f.size, np.float32)
        a_list = []  # w_j σ_j per offset: the weighted mean's noise terms
        for dr, dc in offsets:
            at = centre + (dr * wp + dc)
            zj, sj = zf[at], sf[at]
            g = np.float32(np.exp(-0.5 * (dr * dr + dc * dc) / sigma_px**2))
            keep = okf[at]  # the centre is valid
            if (dr, dc) != (0, 0):
                limit = np.float32(cliff_sigmas) * np.sqrt(s0 * s0 + sj * sj)
                keep &= np.abs(zj - z0) <= limit
            w = np.where(keep, g / (sj * sj), np.float32(0.0)).astype(np.float32)
            total += w
            num += w * (zj - z0)  # relative to the centre: float32 keeps its bits
            a_list.append(w * sj)
        total = np.maximum(total, np.float32(1e-30))
        var = np.zeros(f.size, np.float32)
        tmp = np.empty(f.size, np.float32)
        for i, j, c in pairs:
            np.multiply(a_list[i], a_list[j], out=tmp)
            tmp *= c
            var += tmp
        out_at = f + r0 * cols
        z_flat[out_at] = z0 + num / total
        s_flat[out_at] = np.sqrt(var) / total

    run_strips(strip, range(0, z_um.shape[0], block_rows), threads)
    return z_out, s_out
