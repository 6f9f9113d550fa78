"""Sub-pixel translation with the Keys cubic kernel (a = -0.5), window-independent.

Every output pixel depends only on its 4 x 4 source neighbourhood, so a map
resampled window by window equals the map resampled whole; that is what lets
the out-of-core path reproduce the in-memory one exactly.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

_A = -0.5


def keys_weights(t: float) -> NDArray[np.float32]:
    """The 4 Keys weights for taps at ``base - 1 .. base + 2`` sampling ``base + t``, t in (0, 1].

    Returns
    -------
    (4,) float32
        They sum to 1; for ``t == 1`` they are (0, 0, 1, 0), an exact copy.
    """

    def k(x: float) -> float:
        x = abs(x)
        if x <= 1.0:
            return (_A + 2.0) * x**3 - (_A + 3.0) * x**2 + 1.0
        if x < 2.0:
            return _A * x**3 - 5.0 * _A * x**2 + 8.0 * _A * x - 4.0 * _A
        return 0.0

    return np.array([k(1.0 + t), k(t), k(1.0 - t), k(2.0 - t)], dtype=np.float32)


def _taps_1d(
    src: NDArray[np.float32], ok: NDArray[np.bool_], w: NDArray[np.float32], axis: int
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    n = src.shape[axis] - 3
    out = np.zeros((*src.shape[:axis], n, *src.shape[axis + 1 :]), dtype=np.float32)
    out_ok = np.ones(out.shape[:2], dtype=bool)
    for k in range(4):
        sl: list[Any] = [slice(None)] * src.ndim
        sl[axis] = slice(k, k + n)
        if w[k] != 0.0:
            out += w[k] * src[tuple(sl)]
            out_ok &= ok[tuple(sl[:2])]
    return out, out_ok


def sample_translated(
    src: Any,
    valid: Any,
    *,
    origin_px: tuple[float, float],
    window: tuple[int, int, int, int],
    src_offset: tuple[int, int] = (0, 0),
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """Sample a translated source image on a window of the destination grid.

    Destination pixel ``(r, c)`` takes the source at ``(r - origin_px[0], c - origin_px[1])``.

    Parameters
    ----------
    src
        (h, w) or (h, w, C) array-like (numpy or zarr), read only where needed; float
        values (cast to float32 here).
    valid
        (h, w) array-like of bool/uint8, 1 where the source is measured.
    origin_px
        (row, col) position of source pixel (0, 0) on the destination grid, px (float).
    window
        (r0, r1, c0, c1) destination rows and columns to produce, half-open.
    src_offset
        When ``src`` is a crop, the (row, col) of its pixel (0, 0) in the full source
        whose pixel (0, 0) sits at ``origin_px``. Kept apart from ``origin_px`` so the
        split into whole and fractional pixels never depends on the crop.

    Returns
    -------
    values : (r1 - r0, c1 - c0[, C]) float32
        Interpolated values, 0 where invalid.
    ok : (r1 - r0, c1 - c0) bool
        True where every tap with a non-zero weight was inside the source and valid.
    """
    r0, r1, c0, c1 = window
    h, w = int(src.shape[0]), int(src.shape[1])
    oy, ox = origin_px
    iy, ix = math.floor(oy), math.floor(ox)
    fy, fx = oy - iy, ox - ix
    iy, ix = iy + src_offset[0], ix + src_offset[1]
    # source rows needed: (r - iy) - 2 .. (r - iy) + 1 for r in [r0, r1)
    sr0, sr1 = r0 - iy - 2, r1 - iy + 1
    sc0, sc1 = c0 - ix - 2, c1 - ix + 1
    extra = src.shape[2:]
    block = np.zeros((sr1 - sr0, sc1 - sc0, *extra), dtype=np.float32)
    ok = np.zeros((sr1 - sr0, sc1 - sc0), dtype=bool)
    a0, a1 = max(sr0, 0), min(sr1, h)
    b0, b1 = max(sc0, 0), min(sc1, w)
    if a1 > a0 and b1 > b0:
        part = np.asarray(src[a0:a1, b0:b1], dtype=np.float32)
        pok = np.asarray(valid[a0:a1, b0:b1]).astype(bool) & np.all(
            np.isfinite(part.reshape(part.shape[0], part.shape[1], -1)), axis=2
        )
        block[a0 - sr0 : a1 - sr0, b0 - sc0 : b1 - sc0] = np.where(
            pok.reshape(pok.shape + (1,) * len(extra)), part, 0.0
        )
        ok[a0 - sr0 : a1 - sr0, b0 - sc0 : b1 - sc0] = pok
    wy = keys_weights(1.0 - fy)
    wx = keys_weights(1.0 - fx)
    tmp, tmp_ok = _taps_1d(block, ok, wy, axis=0)
    out, out_ok = _taps_1d(tmp, tmp_ok, wx, axis=1)
    out[~out_ok] = 0.0
    return out, out_ok


def translate(image: NDArray[np.floating[Any]], shift: tuple[float, float]) -> NDArray[np.float32]:
    """Translate a whole (h, w[, C]) image: ``out(u) = image(u - shift)``, edges replicated.

    Parameters
    ----------
    image
        Float image.
    shift
        (rows, cols) shift in px.
    """
    h, w = image.shape[:2]
    pad = math.ceil(max(abs(shift[0]), abs(shift[1]))) + 3
    padded = np.pad(
        np.asarray(image, dtype=np.float32),
        [(pad, pad), (pad, pad)] + [(0, 0)] * (image.ndim - 2),
        mode="edge",
    )
    ones = np.ones(padded.shape[:2], dtype=bool)
    out, _ = sample_translated(
        padded, ones, origin_px=(shift[0] - pad, shift[1] - pad), window=(0, h, 0, w)
    )
    return out
