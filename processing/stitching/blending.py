"""Two-band blending of tiles already placed on a window of the stitched grid.

Low frequencies (a normalised Gaussian of each tile) are blended with smooth
weights that ramp across a band around the seams (``seams.py``), so no step
appears; high frequencies come from one tile only, the highest-priority valid
one (the seam partition's owner), so no detail is doubled (no ghost). Where no
weighted tile is valid (a hole in the tiles of the band), the pixel is the
chosen fallback tile's own value. Masks come from the chosen tile; coverage is
1 wherever any tile is valid.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

TRUNCATE = 4.0


def halo_px(sigma_px: float) -> int:
    """Margin a window needs around it so its low band equals the whole-map low band."""
    return int(TRUNCATE * sigma_px + 0.5) + 1


@dataclass(frozen=True)
class SampledTile:
    """One tile resampled on the part of a window of the stitched grid that it reaches.

    Attributes
    ----------
    offset : (row, col) of this part's pixel (0, 0) in the window
    values : (h, w, C) float32 [R, G, B, height µm, gloss], corrected, 0 where invalid
    ok : (h, w) bool, valid pixels
    masks : (h, w, M) uint8, the tile's masks (nearest source pixel)
    """

    offset: tuple[int, int]
    values: NDArray[np.float32]
    ok: NDArray[np.bool_]
    masks: NDArray[np.uint8]

    def region(self) -> tuple[slice, slice]:
        """The slices of the window this tile covers."""
        r, c = self.offset
        return slice(r, r + self.ok.shape[0]), slice(c, c + self.ok.shape[1])


@dataclass(frozen=True)
class PlacedTile(SampledTile):
    """A sampled tile with its blend weights on the same part of the window.

    Attributes
    ----------
    feather : (h, w) float32 in [0, 1], low-band weight (all 0: a hole fallback)
    priority : (h, w) float32, larger = chosen first for the high band (-inf: never);
        the masks are carried from the chosen tile
    """

    feather: NDArray[np.float32]
    priority: NDArray[np.float32]


def low_band(
    values: NDArray[np.float32], ok: NDArray[np.bool_], sigma_px: float
) -> NDArray[np.float32]:
    """Normalised Gaussian of the valid pixels: ``G(v * ok) / G(ok)``, (h, w, C) float32.

    Zero outside the window (constant mode), so it depends only on pixels within
    ``halo_px(sigma_px)``.
    """
    okf = ok.astype(np.float32)
    k = gaussian_kernel(sigma_px)
    den = _smooth(okf, k)
    num = np.stack([_smooth(values[..., c] * okf, k) for c in range(values.shape[2])], axis=2)
    return np.where(den[..., None] > 1e-6, num / np.maximum(den, 1e-6)[..., None], 0.0).astype(
        np.float32
    )


def gaussian_kernel(sigma_px: float) -> NDArray[np.float32]:
    """The normalised 1-D Gaussian scipy's ``gaussian_filter`` uses (radius ``halo_px - 1``)."""
    r = int(TRUNCATE * sigma_px + 0.5)
    x = np.arange(-r, r + 1, dtype=np.float64)
    phi = np.exp(-0.5 * (x / sigma_px) ** 2)
    return (phi / phi.sum()).astype(np.float32)


def _smooth(image: NDArray[np.float32], kernel: NDArray[np.float32]) -> NDArray[np.float32]:
    """Separable (h, w) float32 convolution, zero beyond the image.

    OpenCV's SIMD float32 filter: ~2.5x less CPU than ``scipy.ndimage`` (double
    accumulation) for the same taps; results differ by float32 rounding only,
    and a pixel's value does not depend on where the image starts (window = whole).
    """
    h, w = image.shape
    # zero columns up to a multiple of 64 (the border is zero anyway): no column falls
    # in OpenCV's scalar tail, whose rounding differs from its SIMD lanes
    padded = np.zeros((h, -(-w // 64) * 64), dtype=np.float32)
    padded[:, :w] = image
    out = cv2.sepFilter2D(padded, -1, kernel, kernel, borderType=cv2.BORDER_CONSTANT)
    return np.ascontiguousarray(out[:, :w], dtype=np.float32)


def blend_two_band(
    tiles: list[PlacedTile],
    *,
    sigma_px: float,
    n_channels: int,
    n_masks: int,
    shape: tuple[int, int],
) -> tuple[NDArray[np.float32], NDArray[np.uint8], NDArray[np.uint8]]:
    """Blend placed tiles: low band weighted, high band from the highest-priority valid tile.

    Parameters
    ----------
    tiles
        Tiles on the same (h, w) window (with any halo already included).
    sigma_px
        Gaussian sigma separating the low and high bands, px.
    n_channels, n_masks, shape
        Output layout, used when ``tiles`` is empty.

    Returns
    -------
    values : (h, w, C) float32, 0 where nothing is covered
    masks : (h, w, M) uint8 from the chosen tile
    coverage : (h, w) uint8, 1 where at least one tile is valid
    """
    h, w = shape
    out = np.zeros((h, w, n_channels), dtype=np.float32)
    masks = np.zeros((h, w, n_masks), dtype=np.uint8)
    if not tiles:
        return out, masks, np.zeros((h, w), dtype=np.uint8)
    wsum = np.zeros((h, w), dtype=np.float32)
    lows: list[NDArray[np.float32] | None] = []
    best = np.full((h, w), -np.inf, dtype=np.float32)
    chosen = np.full((h, w), -1, dtype=np.int32)
    for k, t in enumerate(tiles):
        sl = t.region()
        wk = np.where(t.ok, t.feather, np.float32(0.0))
        if wk.any():
            # the low band of a tile is zero-padded beyond its part, as on the whole map
            lo = low_band(t.values, t.ok, sigma_px)
            out[sl] += wk[..., None] * lo
            wsum[sl] += wk
            lows.append(lo)
        else:
            lows.append(None)
        better = t.ok & (t.priority > best[sl])
        np.copyto(best[sl], t.priority, where=better)
        np.copyto(chosen[sl], k, where=better)
    covered = chosen >= 0
    weighted = wsum > 0
    np.divide(out, np.maximum(wsum, 1e-12)[..., None], out=out)
    for k, t in enumerate(tiles):
        sl = t.region()
        sel = chosen[sl] == k
        if not sel.any():
            continue
        part = out[sl]  # a view: written in place
        # high band on top of the blended low band; where nothing is weighted, the tile itself
        add = sel & weighted[sl]
        if add.any():
            low = lows[k]
            if low is None:
                low = low_band(t.values, t.ok, sigma_px)
            np.add(part, t.values - low, out=part, where=add[..., None])
        own = sel & ~weighted[sl]
        if own.any():
            np.copyto(part, t.values, where=own[..., None])
        np.copyto(masks[sl], t.masks, where=sel[..., None])
    return out, masks, covered.astype(np.uint8)
