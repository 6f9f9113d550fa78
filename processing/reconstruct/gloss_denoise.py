"""Edge-preserving, uncertainty-weighted denoise of the corrected gloss (local linear MMSE).

The corrected gloss divides the measured polarised difference by the response of
the *estimated* normal. At 25 µm the correction's normals (heights smoothed over
0.25 mm plus the photometric x-detail) miss a few degrees of the relief's, and
the response moves by ~5 % per degree of mirror angle (Fresnel), so each pixel
carries a multiplicative error of ~10–20 % that is fine-scale: it averages out
over the normals' own resolution, while the truth has little energy below it.
A plain blur would also smear the sharp edges between matte passages and
glossy strokes, so the estimate is Lee's local linear MMSE (an adaptive Wiener
filter):

    out = μ + k · (g − μ),   k = max(0, v − n²) / v

with μ and v the local mean and variance of the usable gloss in a Gaussian
window of σ ``sigma_px`` (normalised over the usable pixels), and n² the
window's predicted noise variance, μ² · ⟨σ_rel²⟩ from each pixel's own relative
σ (``relative_noise``). Where the window holds only noise (v ≈ n²) the output
is the local mean; across a real edge v ≫ n², k → 1 and the pixel keeps its own
value. Pixels not usable (masked, NaN) take no part and are returned unchanged.

Grid arrays are (rows, cols) float32 on the tile grid.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import numpy.typing as npt

from processing.reconstruct.photometric_normals import HEIGHT_SLOPE_SIGMA_DEG
from processing.reconstruct.threads import run_strips
from processing.virtual_rig.optics import fresnel_rs_rp

F32 = npt.NDArray[np.float32]
BoolArray = npt.NDArray[np.bool_]

#: Below this window σ (grid pixels) the window is a Gaussian; above, two box passes
#: of the same variance (O(1) per pixel: the full tile's σ of 10 px costs ~0.1 s a map).
BOX_FROM_SIGMA_PX = 2.0
#: The normals' error that ``masks.normal_detail_rad`` cannot see (relief finer than the
#: 0.1 mm heights' normals, their own error, the photometric x-slope's), degrees: the σ
#: the photometric blend gives the heights' x-slope (``HEIGHT_SLOPE_SIGMA_DEG``).
UNSEEN_NORMAL_SIGMA_DEG = HEIGHT_SLOPE_SIGMA_DEG
#: Grid rows per strip of ``relative_noise`` on the tile's threads.
STRIP_ROWS = 64
#: Mirror angles of the Fresnel sensitivity table, radians (the rig's lie near 56°).
_THETA_TABLE = np.linspace(0.05, 1.5, 146)


def window_mean(a: F32, sigma_px: float) -> F32:
    """Gaussian-window mean of ``a`` (rows, cols) float32, σ in grid pixels (edges reflected).

    From ``BOX_FROM_SIGMA_PX`` up, two box passes of width w with
    2 · (w² − 1) / 12 = σ² stand in for the Gaussian.
    """
    if sigma_px <= 0.0:
        return a.copy()
    if sigma_px < BOX_FROM_SIGMA_PX:
        return np.asarray(
            cv2.GaussianBlur(a, (0, 0), sigma_px, borderType=cv2.BORDER_REFLECT), np.float32
        )
    w = 2 * round((math.sqrt(6.0 * sigma_px * sigma_px + 1.0) - 1.0) / 2.0) + 1
    out = cv2.blur(a, (w, w), borderType=cv2.BORDER_REFLECT)
    return np.asarray(cv2.blur(out, (w, w), borderType=cv2.BORDER_REFLECT), np.float32)


def fresnel_log_slope(mirror_angle_rad: F32, refractive_index: float) -> F32:
    """|∂ ln(Rs − Rp) / ∂θ| at each mirror angle, per radian (n = 1.495 at 56°: 2.68, 4.7 %/°).

    Parameters
    ----------
    mirror_angle_rad : (rows, cols) float32, θ_j (``GlossGeometry.mirror_angle_rad``)
    refractive_index : of the varnish

    Returns
    -------
    (rows, cols) float32, per radian (NaN where θ_j is NaN)
    """
    rs, rp = fresnel_rs_rp(_THETA_TABLE, refractive_index)
    table = np.abs(np.gradient(np.log(rs - rp), _THETA_TABLE)).astype(np.float32)
    # Linear interpolation in float32 (np.interp works in float64: 3× slower on a tile).
    step = float(_THETA_TABLE[1] - _THETA_TABLE[0])
    t = (mirror_angle_rad - np.float32(_THETA_TABLE[0])) * np.float32(1.0 / step)
    np.clip(t, 0.0, np.float32(len(table) - 1.001), out=t)  # NaN stays NaN
    i = np.nan_to_num(t, nan=0.0).astype(np.intp)
    t -= i
    lo = table[i]
    out = lo + t * (table[i + 1] - lo)
    return np.asarray(out, np.float32)


def relative_noise(
    mirror_angle_rad: F32,
    normal_uncertainty_rad: F32,
    *,
    refractive_index: float,
    unseen_rad: float = math.radians(UNSEEN_NORMAL_SIGMA_DEG),
    threads: int = 1,
) -> F32:
    """Each pixel's predicted relative σ of the corrected gloss from its normal's uncertainty.

    σ_rel = |∂ ln(Rs − Rp)/∂θ| · hypot(σ_n, σ_unseen): a normal off by σ turns the
    mirror angle by up to σ, and the correction's Fresnel factor with it.

    Parameters
    ----------
    mirror_angle_rad : (rows, cols) float32, θ_j (``GlossGeometry.mirror_angle_rad``)
    normal_uncertainty_rad : (rows, cols) float32, σ_n (``masks.normal_detail_rad``: what
        the correction's smoothing removed from the 0.1 mm heights' normals)
    refractive_index : of the varnish
    unseen_rad : the normal's error σ_n cannot see, radians (``UNSEEN_NORMAL_SIGMA_DEG``)
    threads : row strips worked on at once (same result)

    Returns
    -------
    (rows, cols) float32, relative σ (dimensionless)
    """
    out = np.empty(mirror_angle_rad.shape, np.float32)
    unseen2 = np.float32(unseen_rad * unseen_rad)

    def strip(r0: int) -> None:
        # Per pixel: strips give the whole map's values without full-size temporaries.
        b = slice(r0, r0 + STRIP_ROWS)
        nu = normal_uncertainty_rad[b]
        out[b] = fresnel_log_slope(mirror_angle_rad[b], refractive_index) * np.sqrt(
            nu * nu + unseen2
        )

    run_strips(strip, range(0, mirror_angle_rad.shape[0], STRIP_ROWS), threads)
    return out


def lee_denoise(gloss: F32, usable: BoolArray, noise_rel: F32 | float, *, sigma_px: float) -> F32:
    """Local linear-MMSE (Lee) estimate of the gloss with per-pixel multiplicative noise.

    Parameters
    ----------
    gloss : (rows, cols) float32 corrected gloss, relative (NaN = not measured)
    usable : (rows, cols) bool, pixels that are measured and unmasked; only they
        enter the window statistics and only they change
    noise_rel : (rows, cols) float32 (or a scalar), each pixel's relative σ (NaN counts
        as 0)
    sigma_px : σ of the Gaussian window, grid pixels (≤ 0: no change)

    Returns
    -------
    (rows, cols) float32: the estimate on usable pixels, ``gloss`` elsewhere
    """
    if gloss.shape != usable.shape:
        raise ValueError(f"gloss {gloss.shape} and usable {usable.shape} differ in shape")
    use = usable & np.isfinite(gloss)
    if sigma_px <= 0.0 or not use.any():
        return gloss.copy()
    w = use.astype(np.float32)
    x = np.where(use, gloss, np.float32(0.0)).astype(np.float32)
    nr = np.broadcast_to(np.asarray(noise_rel, np.float32), gloss.shape)
    # In place where it can be: the full tile's maps are ~100 MB each.
    inv_den = window_mean(w, sigma_px)
    np.maximum(inv_den, np.float32(1e-6), out=inv_den)
    np.divide(np.float32(1.0), inv_den, out=inv_den)
    mu = window_mean(x, sigma_px)
    mu *= inv_den
    mu2 = mu * mu
    var = window_mean(x * x, sigma_px)
    var *= inv_den
    var -= mu2
    nr2 = np.where(use, nr * nr, np.float32(0.0))
    nr2[~np.isfinite(nr2)] = 0.0  # an undefined σ must not spread NaN over its window
    n2 = window_mean(nr2.astype(np.float32), sigma_px)
    del nr2
    n2 *= inv_den
    n2 *= mu2
    del mu2, inv_den
    # k = clip((v − n²) / v, 0, 1), into n2's buffer.
    np.subtract(var, n2, out=n2)
    np.maximum(var, np.float32(1e-12), out=var)
    np.divide(n2, var, out=n2)
    np.clip(n2, 0.0, 1.0, out=n2)
    del var
    x -= mu
    x *= n2
    x += mu  # μ + k (g − μ)
    return np.asarray(np.where(use, x, gloss), np.float32)


def flat_noise_gain(sigma_px: float) -> float:
    """Predicted σ_out / σ_in of ``lee_denoise`` on a uniform gloss with white noise of known σ.

    The window mean keeps Σw² of the noise variance, and k, clipped at 0 where the
    sample variance falls below the noise, keeps on average as much again
    (E[max(0, ε)²] = Var ε / 2 with Var ε = 2 Σw²): σ_out² ≈ 2 Σw² σ_in², Σw² of
    ``window_mean``'s own kernel (1 / (4π σ²) for a wide Gaussian).
    """
    half = 4 * math.ceil(sigma_px) + 4
    delta = np.zeros((2 * half + 1, 2 * half + 1), np.float32)
    delta[half, half] = 1.0
    kernel = window_mean(delta, sigma_px).astype(np.float64)
    return math.sqrt(2.0 * float(np.sum(kernel * kernel)))
