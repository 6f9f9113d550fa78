"""Photometric and height harmonisation: per-tile gains and per-tile planes, solved globally.

Overlap statistics are gathered per pair on the stitched grid (see
``overlap_stats``); the solves are small dense least-squares problems over all
pairs at once, so no correction accumulates along a row.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


def fit_plane(
    height_um: NDArray[np.float32], valid: NDArray[np.bool_], *, pixel_mm: float, stride: int = 4
) -> tuple[float, float, float]:
    """Least-squares plane ``z = a + bx * x + by * y`` through a tile's valid heights.

    Parameters
    ----------
    height_um : (h, w) float32, µm
    valid : (h, w) bool
    pixel_mm
        Pixel pitch; x (columns) and y (rows) are in mm from the tile's pixel (0, 0) centre.
    stride
        Use every ``stride``-th pixel on each axis (the plane needs few samples).

    Returns
    -------
    (a µm, bx µm/mm, by µm/mm); (0, 0, 0) if fewer than 3 valid samples.
    """
    z = height_um[::stride, ::stride].astype(np.float64)
    ok = valid[::stride, ::stride] & np.isfinite(z)
    if int(ok.sum()) < 3:
        return 0.0, 0.0, 0.0
    rr, cc = np.nonzero(ok)
    x = cc * stride * pixel_mm
    y = rr * stride * pixel_mm
    a = np.column_stack([np.ones_like(x), x, y])
    coef, *_ = np.linalg.lstsq(a, z[ok], rcond=None)
    return float(coef[0]), float(coef[1]), float(coef[2])


@dataclass(frozen=True)
class OverlapStats:
    """Statistics of one pair's overlap on the stitched grid.

    Attributes
    ----------
    i, j : tile indices
    n_px : number of pixels valid in both tiles
    color_mean_i, color_mean_j : (3,) mean linear RGB of each tile over those pixels
    gloss_mean_i, gloss_mean_j : mean gloss of each tile over those pixels
    xy_mm : (B, 2) world (x, y) of block centres, mm
    dh_um : (B,) median of ``h_j - h_i`` in each block, µm
    """

    i: int
    j: int
    n_px: int
    color_mean_i: tuple[float, float, float]
    color_mean_j: tuple[float, float, float]
    gloss_mean_i: float
    gloss_mean_j: float
    xy_mm: NDArray[np.float64]
    dh_um: NDArray[np.float64]


def overlap_stats(
    i: int,
    j: int,
    *,
    color_i: NDArray[np.float32],
    color_j: NDArray[np.float32],
    height_i: NDArray[np.float32],
    height_j: NDArray[np.float32],
    gloss_i: NDArray[np.float32],
    gloss_j: NDArray[np.float32],
    ok: NDArray[np.bool_],
    origin_mm: tuple[float, float],
    pixel_mm: float,
    block_px: int = 32,
) -> OverlapStats:
    """Gather the statistics of an overlap whose two tiles were sampled on the same grid.

    Parameters
    ----------
    color_i, color_j : (h, w, 3) float32
    height_i, height_j, gloss_i, gloss_j : (h, w) float32
    ok : (h, w) bool, valid in both tiles
    origin_mm
        World (x, y) of the top-left corner of the region's pixel (0, 0).
    block_px
        Side of the blocks whose height-difference medians constrain the planes.
    """
    n = int(ok.sum())
    cmi = tuple(float(v) for v in color_i[ok].mean(axis=0)) if n else (0.0, 0.0, 0.0)
    cmj = tuple(float(v) for v in color_j[ok].mean(axis=0)) if n else (0.0, 0.0, 0.0)
    gi = gloss_i[ok]
    gj = gloss_j[ok]
    both = np.isfinite(gi) & np.isfinite(gj)
    xy: list[tuple[float, float]] = []
    dh: list[float] = []
    h, w = ok.shape
    diff = height_j.astype(np.float64) - height_i.astype(np.float64)
    for r0 in range(0, h - block_px // 2, block_px):
        for c0 in range(0, w - block_px // 2, block_px):
            m = ok[r0 : r0 + block_px, c0 : c0 + block_px]
            if m.sum() < max(8, m.size // 4):
                continue
            d = diff[r0 : r0 + block_px, c0 : c0 + block_px][m]
            rows, cols = m.shape
            xy.append(
                (
                    origin_mm[0] + (c0 + cols / 2) * pixel_mm,
                    origin_mm[1] + (r0 + rows / 2) * pixel_mm,
                )
            )
            dh.append(float(np.median(d)))
    return OverlapStats(
        i=i,
        j=j,
        n_px=n,
        color_mean_i=(cmi[0], cmi[1], cmi[2]),
        color_mean_j=(cmj[0], cmj[1], cmj[2]),
        gloss_mean_i=float(gi[both].mean()) if both.any() else float("nan"),
        gloss_mean_j=float(gj[both].mean()) if both.any() else float("nan"),
        xy_mm=np.array(xy, dtype=np.float64).reshape(-1, 2),
        dh_um=np.array(dh, dtype=np.float64),
    )


def solve_gains(
    n_tiles: int, pairs: list[tuple[int, int, float, float, float]]
) -> NDArray[np.float64]:
    """Per-tile multiplicative gains from overlap means, least squares in log space.

    Parameters
    ----------
    n_tiles
        Number of tiles.
    pairs
        ``(i, j, mean_i, mean_j, weight)`` per overlap; non-positive or non-finite
        means are skipped.

    Returns
    -------
    (n_tiles,) float64 gains ``g`` with ``g_i * mean_i ≈ g_j * mean_j`` and a
    geometric mean of 1 over each connected set of tiles; 1 for tiles with no overlap.
    """
    rows: list[NDArray[np.float64]] = []
    rhs: list[float] = []
    wts: list[float] = []
    for i, j, mi, mj, w in pairs:
        if not (mi > 0 and mj > 0 and np.isfinite(mi) and np.isfinite(mj)):
            continue
        row = np.zeros(n_tiles)
        row[i], row[j] = 1.0, -1.0
        rows.append(row)
        rhs.append(float(np.log(mj) - np.log(mi)))
        wts.append(float(w))
    if not rows:
        return np.ones(n_tiles)
    a = np.array(rows)
    b = np.array(rhs)
    sw = np.sqrt(np.array(wts) / max(wts))
    # gauge: minimum-norm log gains (sum of log gains zero per component)
    lg, *_ = np.linalg.lstsq(a * sw[:, None], b * sw, rcond=None)
    return np.asarray(np.exp(lg))


def solve_height_planes(
    n_tiles: int, stats: list[OverlapStats], *, centre_mm: tuple[float, float]
) -> NDArray[np.float64]:
    """Per-tile height corrections ``c_k(x, y) = a + bx (x - x0) + by (y - y0)`` (µm).

    Solves ``h_i + c_i = h_j + c_j`` at every block of every overlap by least
    squares; the minimum-norm solution leaves the mean correction zero, so the
    common plane is not moved.

    Parameters
    ----------
    n_tiles
        Number of tiles.
    stats
        Overlap statistics (``dh_um = h_j - h_i`` at ``xy_mm``).
    centre_mm
        (x0, y0) world point the tilts turn about, mm (the painting centre keeps
        the problem well conditioned).

    Returns
    -------
    (n_tiles, 3) float64: a (µm), bx (µm/mm), by (µm/mm) per tile.
    """
    blocks: list[NDArray[np.float64]] = []
    rhs: list[NDArray[np.float64]] = []
    for s in stats:
        if s.dh_um.size == 0:
            continue
        x = s.xy_mm[:, 0] - centre_mm[0]
        y = s.xy_mm[:, 1] - centre_mm[1]
        a = np.zeros((x.size, 3 * n_tiles))
        w = np.sqrt(1.0 / x.size)  # each overlap counts the same whatever its size
        for k, sign in ((s.i, 1.0), (s.j, -1.0)):
            a[:, 3 * k] = sign * w
            a[:, 3 * k + 1] = sign * w * x
            a[:, 3 * k + 2] = sign * w * y
        blocks.append(a)
        rhs.append(w * s.dh_um)
    if not blocks:
        return np.zeros((n_tiles, 3))
    sol, *_ = np.linalg.lstsq(np.vstack(blocks), np.concatenate(rhs), rcond=None)
    return np.asarray(sol.reshape(n_tiles, 3))
