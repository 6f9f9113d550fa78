"""The seam partition and the low-band weights of seam-band blending (geometry only).

Every pixel of the stitched grid is owned by one tile: the one whose centre is
nearest (Euclidean, px) among the tiles that cover it at least half a band deep
from their own edge (or, where none does, among all tiles that cover it). The
owner's detail is the pixel's high band. A tile's low-band weight is the
indicator of the pixels it owns, smoothed by a kernel of support ``band_px``:
a ramp across a band of finite width around the seams of its cells, zero
outside that band. Where tiles abut, weights sum to 1 (the sum of the
indicators is 1 and smoothing keeps it). Everything here comes from the
layout (origins, shapes) and never from pixels, so which tiles a window needs
is known before any is read.

The indicators are computed on a coarse grid of step ``g = band_px / 16``
aligned to the canvas (row ``i * g``), smoothed there by two 9-point box
filters (integer sums: exact, so a window's weights equal the whole map's) and
interpolated bilinearly to the pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from processing.stitching.layout import Rect

BOX = 9  # each box filter, coarse points; two of them span 16 coarse steps = band
REACH = BOX - 1  # coarse points a smoothed indicator reaches beyond its cell
_SHALLOW = 1e6  # priority penalty of a pixel less than half a band inside its tile


@dataclass(frozen=True)
class TileRect:
    """Where a tile lies on the stitched grid: (row, col) of its pixel (0, 0) and its shape."""

    origin_px: tuple[float, float]
    shape: tuple[int, int]

    def covered(self) -> Rect:
        """Integer rows/cols whose pixels a resampling of the tile can reach."""
        oy, ox = self.origin_px
        return (
            math.floor(oy),
            math.ceil(oy + self.shape[0]),
            math.floor(ox),
            math.ceil(ox + self.shape[1]),
        )


def band_geometry(band_px: float) -> tuple[int, float]:
    """Coarse step ``g`` and the effective band ``16 g`` (>= ``band_px``), px."""
    g = max(1, math.ceil(band_px / (2 * (BOX - 1))))
    return g, float(2 * (BOX - 1) * g)


def seam_band_px(
    band_mm: float, *, pixel_mm: float, halo_px: int, overlap_px: tuple[float, float]
) -> float:
    """Band width on the grid, px: a multiple of 16 (``band_geometry``).

    ``band_mm`` in px, but at least two low-band halos (so the weight changes
    little across the low band's Gaussian) and at most the narrower typical
    overlap (so each tile of a seam still covers the whole band).
    """
    want = max(band_mm / pixel_mm, 2.0 * halo_px)
    limit = max(min(overlap_px), 16.0)
    band = band_geometry(min(want, limit))[1]
    return band if band <= limit else 2.0 * (BOX - 1) * max(1, int(limit // 16))


def priority(
    tile: TileRect, rows: NDArray[np.int64], cols: NDArray[np.int64], band_px: float
) -> NDArray[np.float64]:
    """Ownership priority of a tile at pixels ``rows x cols`` (stitched-grid indices).

    Returns
    -------
    (len(rows), len(cols)) float64
        ``-distance`` from the pixel centre to the tile centre, px; ``-1e6`` more
        where the pixel is less than ``band_px / 2`` inside the tile; ``-inf``
        where the tile does not cover the pixel.
    """
    return priority_at(tile, rows[:, None], cols[None, :], band_px)


def priority_at(
    tile: TileRect, rows: NDArray[np.int64], cols: NDArray[np.int64], band_px: float
) -> NDArray[np.float64]:
    """``priority`` at the points ``(rows, cols)`` (arrays that broadcast), float64."""
    oy, ox = tile.origin_px
    th, tw = tile.shape
    y = rows.astype(np.float64) + 0.5 - oy
    x = cols.astype(np.float64) + 0.5 - ox
    dist = np.hypot(y - th / 2.0, x - tw / 2.0)
    depth = np.minimum(np.minimum(y, th - y), np.minimum(x, tw - x))
    p = -dist - np.where(depth < band_px / 2.0, _SHALLOW, 0.0)
    r0, r1, c0, c1 = tile.covered()
    inside = (rows >= r0) & (rows < r1) & (cols >= c0) & (cols < c1)
    return np.where(inside, p, -np.inf)


def _box(a: NDArray[np.int64], axis: int) -> NDArray[np.int64]:
    """Sum over BOX points centred on each point along ``axis`` (zero beyond), exact."""
    r = BOX // 2
    pad = [(0, 0), (0, 0)]
    pad[axis] = (r + 1, r)
    c = np.cumsum(np.pad(a, pad), axis=axis)
    n = a.shape[axis]
    hi = np.take(c, np.arange(BOX, BOX + n), axis=axis)
    lo = np.take(c, np.arange(0, n), axis=axis)
    return np.asarray(hi - lo)


@dataclass(frozen=True)
class BandWeights:
    """Smoothed ownership of the tiles over a region, on the coarse grid.

    Attributes
    ----------
    step : coarse step g, px
    origin : (i0, j0) coarse index of ``weights[:, 0, 0]`` (pixel row ``i0 * g``)
    tiles : indices (into the list given) of the tiles with any weight here
    weights : (len(tiles), n_i, n_j) float64 in [0, 1]
    """

    step: int
    origin: tuple[int, int]
    tiles: list[int]
    weights: NDArray[np.float64]

    def at(self, n: int, rect: Rect) -> NDArray[np.float32]:
        """Weight of ``tiles[n]`` at the pixels of ``rect``, (h, w) float32 (bilinear)."""
        g = self.step
        w = self.weights[n]

        def axis(lo: int, hi: int, o: int) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
            t = np.arange(lo, hi, dtype=np.int64)
            i = t // g
            return i - o, (t - i * g) / g

        i, fi = axis(rect[0], rect[1], self.origin[0])
        j, fj = axis(rect[2], rect[3], self.origin[1])
        rows = w[i] * (1.0 - fi)[:, None] + w[i + 1] * fi[:, None]
        out = rows[:, j] * (1.0 - fj)[None, :] + rows[:, j + 1] * fj[None, :]
        return out.astype(np.float32)


def band_weights(tiles: list[TileRect], region: Rect, band_px: float) -> BandWeights:
    """Low-band weights of ``tiles`` wherever they are non-zero over ``region``.

    ``tiles`` must hold every tile that covers ``region`` grown by ``band_px``
    (ownership there decides the weights inside); tiles whose smoothed
    ownership is zero over the whole region are left out of ``tiles`` of the
    result: their band does not reach it.
    """
    g, _ = band_geometry(band_px)
    i0, i1 = region[0] // g, region[1] // g + 2  # +2: bilinear needs the next point
    j0, j1 = region[2] // g, region[3] // g + 2
    # ownership on the coarse points, grown by the smoothing's reach
    ri = np.arange(i0 - REACH, i1 + REACH, dtype=np.int64) * g
    cj = np.arange(j0 - REACH, j1 + REACH, dtype=np.int64) * g
    best = np.full((ri.size, cj.size), -np.inf)
    owner = np.full((ri.size, cj.size), -1, dtype=np.int64)
    for n, t in enumerate(tiles):
        p = priority(t, ri, cj, band_px)
        better = p > best
        best = np.where(better, p, best)
        owner = np.where(better, n, owner)
    keep: list[int] = []
    weights: list[NDArray[np.float64]] = []
    for n in np.unique(owner[owner >= 0]).tolist():
        ind = (owner == n).astype(np.int64)
        s = _box(_box(_box(_box(ind, 0), 0), 1), 1)  # separable: box x box on each axis
        s = s[REACH:-REACH, REACH:-REACH]
        if s.any():
            keep.append(int(n))
            weights.append(s / float(BOX**4))
    arr = np.stack(weights) if weights else np.zeros((0, i1 - i0, j1 - j0))
    return BandWeights(step=g, origin=(i0, j0), tiles=keep, weights=arr)


def reach_px(band_px: float) -> int:
    """How far beyond a region a tile can influence its weights: band/2 + 2 coarse steps."""
    g, band = band_geometry(band_px)
    return int(band / 2) + 2 * g
