"""Pairwise registration: whitened, windowed phase correlation of color and height together.

Conventions: images are (C, h, w) stacks of feature channels of the same
overlap region cut from two tiles with the *expected* (stage) offset. If the
true offset differs from the expected one by ``e`` (rows, cols), then
``a(u) = b(u - e)`` and the correlation peaks at ``e``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.signal.windows import tukey

from processing.stitching.resample import translate

FloatStack = NDArray[np.float32]


@dataclass(frozen=True)
class Correlation:
    """Result of one phase correlation.

    Attributes
    ----------
    shift_px : (row, col) shift ``e`` of the peak, px (sub-pixel).
    score : height of the whitened correlation peak, 1 for identical images, ~0 for unrelated.
    """

    shift_px: tuple[float, float]
    score: float


def feature_stack(
    color: NDArray[np.float32], height_um: NDArray[np.float32], valid: NDArray[np.bool_]
) -> FloatStack:
    """The registration channels of a tile region: log-luminance and height.

    Parameters
    ----------
    color : (h, w, 3) float32 linear RGB
    height_um : (h, w) float32, plane already removed
    valid : (h, w) bool

    Returns
    -------
    (2, h, w) float32
        Each channel zero-mean over valid pixels, 0 where invalid. The log makes a
        per-tile gain an additive constant, which the mean removes.
    """
    lum = np.log(np.clip(color.mean(axis=2), 1e-4, None)).astype(np.float32)
    out = np.zeros((2, *lum.shape), dtype=np.float32)
    for k, ch in enumerate((lum, height_um.astype(np.float32))):
        good = valid & np.isfinite(ch)
        if good.any():
            out[k] = np.where(good, ch - float(ch[good].mean()), 0.0)
    return out


def _window(shape: tuple[int, int], alpha: float) -> NDArray[np.float32]:
    wy = tukey(shape[0], alpha).astype(np.float32)
    wx = tukey(shape[1], alpha).astype(np.float32)
    return np.outer(wy, wx)


def _cross_power(a: FloatStack, b: FloatStack, alpha: float) -> NDArray[np.complex128]:
    """Sum over channels of the whitened cross-power spectrum, normalised to peak 1."""
    win = _window(a.shape[1:], alpha)
    total = np.zeros(a.shape[1:], dtype=np.complex128)
    used = 0
    for ca, cb in zip(a, b, strict=True):
        if not (ca.any() and cb.any()):
            continue
        fa = np.fft.fft2(ca * win)
        fb = np.fft.fft2(cb * win)
        prod = fa * np.conj(fb)
        mag = np.abs(prod)
        total += prod / (mag + 1e-12 * mag.max() + 1e-30)
        used += 1
    return total / max(used, 1)


def _upsampled_cc(
    r: NDArray[np.complex128], centre: tuple[float, float], *, up: int, half: float
) -> NDArray[np.float64]:
    """Cross-correlation at shifts ``centre + k / up`` for |k / up| <= half (matrix DFT)."""
    h, w = r.shape
    n = round(2 * half * up) + 1
    offs = (np.arange(n) - (n - 1) / 2) / up
    ky = np.fft.fftfreq(h)
    kx = np.fft.fftfreq(w)
    ey = np.exp(2j * np.pi * np.outer(centre[0] + offs, ky))
    ex = np.exp(2j * np.pi * np.outer(kx, centre[1] + offs))
    return np.real(ey @ r @ ex) / (h * w)


def phase_correlate(
    a: FloatStack,
    b: FloatStack,
    *,
    max_shift_px: float,
    upsample: int = 16,
    tukey_alpha: float = 0.5,
) -> Correlation:
    """Whitened, Tukey-windowed phase correlation, searched within a disc, refined to sub-pixel.

    Parameters
    ----------
    a, b : (C, h, w) float32
        Feature stacks of the same region from two tiles (see ``feature_stack``).
    max_shift_px
        Radius of the search disc around zero shift (the stage prior), px.
    upsample
        Sub-pixel refinement factor of the matrix-DFT upsampled correlation.
    tukey_alpha
        Taper fraction of the Tukey window on each axis.

    Returns
    -------
    Correlation
        Peak shift ``e`` (rows, cols) with ``a(u) = b(u - e)``, and the peak score.
    """
    r = _cross_power(a, b, tukey_alpha)
    cc = np.real(np.fft.ifft2(r))
    h, w = cc.shape
    dy = np.fft.fftfreq(h, 1.0 / h)[:, None]
    dx = np.fft.fftfreq(w, 1.0 / w)[None, :]
    cc = np.where(dy**2 + dx**2 <= max_shift_px**2, cc, -np.inf)
    iy, ix = np.unravel_index(int(np.argmax(cc)), cc.shape)
    peak = (float(dy[iy, 0]), float(dx[0, ix]))
    fine = _upsampled_cc(r, peak, up=upsample, half=1.0)
    jy, jx = np.unravel_index(int(np.argmax(fine)), fine.shape)
    n = fine.shape[0]
    sub = [0.0, 0.0]
    # parabolic fit through the upsampled peak and its neighbours
    for axis, j in ((0, jy), (1, jx)):
        if 0 < j < n - 1:
            line = fine[:, jx] if axis == 0 else fine[jy, :]
            den = line[j - 1] - 2 * line[j] + line[j + 1]
            sub[axis] = 0.5 * (line[j - 1] - line[j + 1]) / den if den < 0 else 0.0
    shift = (
        peak[0] + ((jy + sub[0]) - (n - 1) / 2) / upsample,
        peak[1] + ((jx + sub[1]) - (n - 1) / 2) / upsample,
    )
    return Correlation(shift_px=shift, score=float(fine[jy, jx]))


def _normalised(stack: FloatStack, sl: tuple[slice, slice]) -> FloatStack:
    out = np.zeros_like(stack)
    for k in range(stack.shape[0]):
        core = stack[k][sl]
        sd = float(core.std())
        if sd > 0:
            out[k] = (stack[k] - float(core.mean())) / sd
    return out


def lucas_kanade_refine(
    a: FloatStack,
    b: FloatStack,
    shift_px: tuple[float, float],
    *,
    iterations: int = 4,
    max_step_px: float = 1.0,
) -> tuple[float, float]:
    """Refine a shift by Gauss-Newton on ``sum (a(u) - b(u - e))**2`` over the interior.

    Parameters
    ----------
    a, b : (C, h, w) float32
        Feature stacks; each channel is normalised (zero mean, unit std) here, so
        per-tile gains and height offsets do not bias the fit.
    shift_px
        Starting shift ``e`` (rows, cols), e.g. from ``phase_correlate``.
    iterations
        Gauss-Newton steps.
    max_step_px
        The refined shift must stay within this distance of the start, else the
        start is returned unchanged.

    Returns
    -------
    (row, col) refined shift, px.
    """
    h, w = a.shape[1:]
    m = math.ceil(max(abs(shift_px[0]), abs(shift_px[1]))) + 4
    if h <= 2 * m + 8 or w <= 2 * m + 8:
        return shift_px
    core = (slice(m, h - m), slice(m, w - m))
    an = _normalised(a, core)
    bn = _normalised(b, core)
    e = np.array(shift_px, dtype=np.float64)
    for _ in range(iterations):
        g00 = g01 = g11 = v0 = v1 = 0.0
        for k in range(an.shape[0]):
            bs = translate(bn[k], (float(e[0]), float(e[1])))
            grads = np.gradient(bs)
            res = (an[k] - bs)[core]
            gy, gx = grads[0][core], grads[1][core]
            g00 += float((gy * gy).sum())
            g01 += float((gy * gx).sum())
            g11 += float((gx * gx).sum())
            # d/de b(u - e) = -grad b(u - e)
            v0 += float((gy * res).sum())
            v1 += float((gx * res).sum())
        det = g00 * g11 - g01 * g01
        if det <= 0:
            return shift_px
        step = np.array([g11 * v0 - g01 * v1, -g01 * v0 + g00 * v1]) / det
        e = e - step
        if float(np.hypot(*step)) < 1e-3:
            break
    if float(np.hypot(*(e - np.array(shift_px)))) > max_step_px:
        return shift_px
    return float(e[0]), float(e[1])


def centre_crop(shape: tuple[int, int], limit: int) -> tuple[slice, slice]:
    """Slices of the central part of an (h, w) region no larger than ``limit`` on each axis."""
    out: list[Any] = []
    for n in shape:
        k = min(n, limit)
        s = (n - k) // 2
        out.append(slice(s, s + k))
    return out[0], out[1]


def decimation_factor(shape: tuple[int, int], coarse_px: int) -> int:
    """Smallest integer factor that brings an (h, w) window to at most ``coarse_px`` per side."""
    return max(1, math.ceil(max(shape) / coarse_px))


def decimate(stack: FloatStack, factor: int) -> FloatStack:
    """Block mean of a (C, h, w) stack over ``factor`` x ``factor`` blocks (remainder cut).

    Returns
    -------
    (C, h // factor, w // factor) float32. Both images of a pair are cut on the same
    grid, so a shift ``e`` becomes ``e / factor`` with no offset.
    """
    if factor == 1:
        return stack
    c, h, w = stack.shape
    hh, ww = h // factor, w // factor
    q = stack[:, : hh * factor, : ww * factor].reshape(c, hh, factor, ww, factor)
    return q.mean(axis=(2, 4), dtype=np.float32)


def coarse_correlate(
    a: FloatStack, b: FloatStack, *, max_shift_px: float, coarse_px: int, upsample: int
) -> tuple[Correlation, int]:
    """Phase correlation on the pair decimated to at most ``coarse_px`` per side.

    Returns the correlation in full-resolution px and the factor used. The score
    is that of the decimated windows, so true and false matches (``null`` pairs,
    correlated the same way) are compared on the same footing.
    """
    f = decimation_factor((a.shape[1], a.shape[2]), coarse_px)
    corr = phase_correlate(
        decimate(a, f), decimate(b, f), max_shift_px=max_shift_px / f, upsample=upsample
    )
    return Correlation((corr.shift_px[0] * f, corr.shift_px[1] * f), corr.score), f


def textured_patches(
    a: FloatStack, *, patch_px: tuple[int, int], margin_px: int, count: int
) -> list[tuple[int, int]]:
    """Top-left corners of the ``count`` most textured, disjoint patches of ``a``.

    Texture is the gradient energy summed over the channels, each scaled by its
    own standard deviation (so log-luminance and height weigh alike). Candidates
    are the cells of a grid of ``patch_px`` (rows, cols) inside a ``margin_px`` border.
    """
    _, h, w = a.shape
    ph, pw = patch_px
    energy = np.zeros((h, w), dtype=np.float32)
    for ch in a:
        sd = float(ch.std())
        if sd > 0:
            gy, gx = np.gradient(ch / sd)
            energy += gy * gy + gx * gx
    cands: list[tuple[float, int, int]] = []
    for y in range(margin_px, h - margin_px - ph + 1, ph):
        for x in range(margin_px, w - margin_px - pw + 1, pw):
            cands.append((float(energy[y : y + ph, x : x + pw].sum()), y, x))
    cands.sort(reverse=True)
    return [(y, x) for _, y, x in cands[:count]]


def _zero_mean(stack: FloatStack) -> FloatStack:
    return (stack - stack.mean(axis=(1, 2), keepdims=True)).astype(np.float32)


def register_coarse_to_fine(
    a: FloatStack,
    b: FloatStack,
    *,
    max_shift_px: float,
    upsample: int = 16,
    coarse_px: int = 512,
    patch_px: int = 256,
    patches: int = 3,
    refine: bool = True,
) -> Correlation:
    """Coarse-to-fine registration of two feature stacks of the same overlap.

    1. Whitened, windowed phase correlation of both channels together on the pair
       decimated (block mean) to at most ``coarse_px`` per side, searched within
       ``max_shift_px`` of the prior; its score is the pair's score.
    2. At full resolution, the ``patches`` most textured ``patch_px`` patches of
       ``a`` are correlated with ``b`` cut at the rounded coarse shift, searched
       within the coarse step (factor + 1 px), refined to sub-pixel
       (upsampled correlation, then Lucas-Kanade); the median of their shifts
       is the result.

    Patches are cut to the overlap on an axis where it is thinner than
    ``patch_px``. When the pair already fits in ``coarse_px`` (factor 1), or is
    too thin for 32-px patches, step 2 is the Lucas-Kanade step on the central
    512 px of the pair.

    Parameters
    ----------
    a, b : (C, h, w) float32
        Feature stacks (``feature_stack``) of the same region of the two tiles,
        ``a(u) = b(u - e)``.

    Returns
    -------
    Correlation
        ``e`` (rows, cols) px and the coarse score.
    """
    coarse, f = coarse_correlate(
        a, b, max_shift_px=max_shift_px, coarse_px=coarse_px, upsample=upsample
    )
    e = coarse.shift_px
    d = (round(e[0]), round(e[1]))
    margin = max(abs(d[0]), abs(d[1])) + 1
    # a thin overlap gets patches as wide as it allows (rows, cols)
    ph = min(patch_px, a.shape[1] - 2 * margin)
    pw = min(patch_px, a.shape[2] - 2 * margin)
    if f == 1 or min(ph, pw) < 32:
        if refine:
            sl = centre_crop((a.shape[1], a.shape[2]), 512)
            e = lucas_kanade_refine(a[:, sl[0], sl[1]], b[:, sl[0], sl[1]], e)
        return Correlation(e, coarse.score)
    found: list[tuple[float, float]] = []
    for y, x in textured_patches(a, patch_px=(ph, pw), margin_px=margin, count=patches):
        pa = _zero_mean(a[:, y : y + ph, x : x + pw])
        pb = _zero_mean(b[:, y - d[0] : y - d[0] + ph, x - d[1] : x - d[1] + pw])
        fine = phase_correlate(pa, pb, max_shift_px=f + 1.0, upsample=upsample)
        r = fine.shift_px
        if refine:
            r = lucas_kanade_refine(pa, pb, r)
        found.append((d[0] + r[0], d[1] + r[1]))
    arr = np.array(found)
    return Correlation((float(np.median(arr[:, 0])), float(np.median(arr[:, 1]))), coarse.score)
