"""The units of work of a stitch: per tile, per pair and per output window.

Each task reads only the regions it needs from a ``TileSource`` and returns
small results (or, for windows, arrays), so the same functions run in-process
or on Dask workers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from processing.stitching.blending import SampledTile
from processing.stitching.harmonise import OverlapStats, fit_plane, overlap_stats
from processing.stitching.layout import Rect
from processing.stitching.registration import (
    centre_crop,
    coarse_correlate,
    feature_stack,
    register_coarse_to_fine,
)
from processing.stitching.resample import sample_translated
from processing.stitching.tile_source import TileSource

N_CHANNELS = 5  # R, G, B, height, gloss
MASKS = ("mask_normal", "mask_shadow")  # always carried
INFILLED = "mask_infilled"  # carried when every tile has it


@dataclass(frozen=True)
class TileCorrection:
    """Everything applied to one tile's values on the stitched grid.

    ``height += a + b_row * R + b_col * C`` (R, C stitched-grid indices), color
    times ``gain_rgb``, gloss times ``gain_gloss``.
    """

    gain_rgb: tuple[float, float, float] = (1.0, 1.0, 1.0)
    gain_gloss: float = 1.0
    plane: tuple[float, float, float] = (0.0, 0.0, 0.0)


def color_scale(source: TileSource, k: int) -> float:
    """Factor from stored color to reflectance: 1/65535 for uint16, 1 for float32."""
    return 1.0 / 65535.0 if source.info(k).color_dtype == "uint16" else 1.0


def tile_plane_task(source: TileSource, k: int) -> tuple[float, float, float]:
    """Best-fit plane of tile ``k``'s height in its own pixel indices: (a, b_row, b_col) µm/px."""
    info = source.info(k)
    h = np.asarray(source.array(k, "height_um")[...], dtype=np.float32)
    v = np.asarray(source.array(k, "valid")[...]).astype(bool)
    a, bx, by = fit_plane(h, v, pixel_mm=info.pixel_mm)
    return a, by * info.pixel_mm, bx * info.pixel_mm


def _region_features(
    source: TileSource, k: int, rect: Rect, plane: tuple[float, float, float]
) -> NDArray[np.float32]:
    r0, r1, c0, c1 = rect
    color = np.asarray(source.array(k, "color_linear")[r0:r1, c0:c1], dtype=np.float32)
    color *= color_scale(source, k)
    height = np.asarray(source.array(k, "height_um")[r0:r1, c0:c1], dtype=np.float32)
    rr = np.arange(r0, r1, dtype=np.float32)[:, None]
    cc = np.arange(c0, c1, dtype=np.float32)[None, :]
    height = height - (plane[0] + plane[1] * rr + plane[2] * cc)
    valid = np.asarray(source.array(k, "valid")[r0:r1, c0:c1]).astype(bool)
    return feature_stack(color, height.astype(np.float32), valid)


@dataclass(frozen=True)
class PairResult:
    """One pair registration: offset p_j - p_i (rows, cols) px and the peak score."""

    i: int
    j: int
    expected_px: tuple[float, float]
    offset_px: tuple[float, float]
    score: float


def pair_rects(
    prior_i: tuple[float, float],
    prior_j: tuple[float, float],
    overlap: Rect,
    max_window_px: int,
) -> tuple[Rect, Rect, tuple[int, int]]:
    """Tile-coordinate rects of the overlap in i and j, and the integer expected offset."""
    pi = (round(prior_i[0]), round(prior_i[1]))
    d0 = (round(prior_j[0] - prior_i[0]), round(prior_j[1] - prior_i[1]))
    r0, r1, c0, c1 = overlap
    sr, sc = centre_crop((r1 - r0, c1 - c0), max_window_px)
    r0, r1 = r0 + sr.start, r0 + sr.stop
    c0, c1 = c0 + sc.start, c0 + sc.stop
    ri = (r0 - pi[0], r1 - pi[0], c0 - pi[1], c1 - pi[1])
    rj = (ri[0] - d0[0], ri[1] - d0[0], ri[2] - d0[1], ri[3] - d0[1])
    return ri, rj, d0


def register_pair_task(
    source: TileSource,
    i: int,
    j: int,
    *,
    prior_i: tuple[float, float],
    prior_j: tuple[float, float],
    overlap: Rect,
    planes: tuple[tuple[float, float, float], tuple[float, float, float]],
    max_shift_px: float,
    max_window_px: int,
    upsample: int,
    refine: bool,
    coarse_px: int = 512,
    patch_px: int = 256,
    patches: int = 3,
) -> PairResult:
    """Register tiles ``i`` and ``j`` over their prior overlap (stitched-grid rect ``overlap``).

    Only the central ``max_window_px`` of the overlap is read (three maps of each
    tile); ``register_coarse_to_fine`` does the rest.
    """
    ri, rj, d0 = pair_rects(prior_i, prior_j, overlap, max_window_px)
    a = _region_features(source, i, ri, planes[0])
    b = _region_features(source, j, rj, planes[1])
    corr = register_coarse_to_fine(
        a,
        b,
        max_shift_px=max_shift_px,
        upsample=upsample,
        coarse_px=coarse_px,
        patch_px=patch_px,
        patches=patches,
        refine=refine,
    )
    e = corr.shift_px
    return PairResult(
        i=i,
        j=j,
        expected_px=(prior_j[0] - prior_i[0], prior_j[1] - prior_i[1]),
        offset_px=(d0[0] + e[0], d0[1] + e[1]),
        score=corr.score,
    )


def null_pair_task(
    source: TileSource,
    i: int,
    j: int,
    *,
    rect_i: Rect,
    rect_j: Rect,
    planes: tuple[tuple[float, float, float], tuple[float, float, float]],
    max_shift_px: float,
    upsample: int,
    coarse_px: int = 512,
) -> tuple[float, float]:
    """Correlate two windows that do not overlap: (score, |shift| px) of a false match.

    Scored like a real pair's coarse stage (``coarse_correlate``), so the
    threshold it gives applies to the real pairs' scores.
    """
    a = _region_features(source, i, rect_i, planes[0])
    b = _region_features(source, j, rect_j, planes[1])
    corr, _ = coarse_correlate(
        a, b, max_shift_px=max_shift_px, coarse_px=coarse_px, upsample=upsample
    )
    return corr.score, float(math.hypot(*corr.shift_px))


@dataclass(frozen=True)
class Placement:
    """Where tile ``k`` lands on the stitched grid and how it is corrected."""

    k: int
    origin_px: tuple[float, float]
    shape: tuple[int, int]
    correction: TileCorrection


def place_tile(
    source: TileSource,
    p: Placement,
    window: Rect,
    *,
    with_masks: bool = True,
    mask_names: tuple[str, ...] = MASKS,
) -> SampledTile | None:
    """Sample tile ``p.k`` on the part of ``window`` it reaches, corrected; None if disjoint.

    The masks are the maps ``mask_names`` (``MASKS``).

    ``with_masks=False`` skips reading the masks (left zero), for statistics.
    """
    oy, ox = p.origin_px
    th, tw = p.shape
    # destination rows/cols whose source position lies inside the tile
    r0, r1 = max(window[0], math.floor(oy)), min(window[1], math.ceil(oy + th))
    c0, c1 = max(window[2], math.floor(ox)), min(window[3], math.ceil(ox + tw))
    if r1 <= r0 or c1 <= c0:
        return None
    part: Rect = (r0, r1, c0, c1)
    # read the tile region under it once (plus the 2-px interpolation margin)
    tr0, tr1 = max(math.floor(r0 - oy) - 3, 0), min(math.ceil(r1 - oy) + 3, th)
    tc0, tc1 = max(math.floor(c0 - ox) - 3, 0), min(math.ceil(c1 - ox) + 3, tw)
    sub = (slice(tr0, tr1), slice(tc0, tc1))
    valid = np.asarray(source.array(p.k, "valid")[sub]).astype(bool)
    color = np.asarray(source.array(p.k, "color_linear")[sub], dtype=np.float32)
    height = np.asarray(source.array(p.k, "height_um")[sub], dtype=np.float32)
    gloss = np.asarray(source.array(p.k, "gloss")[sub], dtype=np.float32)
    stack = np.concatenate([color, height[..., None], gloss[..., None]], axis=2)
    values, ok = sample_translated(
        stack, valid, origin_px=(oy, ox), window=part, src_offset=(tr0, tc0)
    )
    if not ok.any():
        return None
    c = p.correction
    scale = color_scale(source, p.k)
    values[..., 0:3] *= np.array(c.gain_rgb, dtype=np.float32) * np.float32(scale)
    rr = np.arange(r0, r1, dtype=np.float64)[:, None]
    cc = np.arange(c0, c1, dtype=np.float64)[None, :]
    values[..., 3] += (c.plane[0] + c.plane[1] * rr + c.plane[2] * cc).astype(np.float32)
    values[..., 4] *= np.float32(c.gain_gloss)
    values[~ok] = 0.0
    # masks: nearest source pixel
    mr = np.clip(np.floor(np.arange(r0, r1) + 0.5 - oy).astype(int) - tr0, 0, tr1 - tr0 - 1)
    mc = np.clip(np.floor(np.arange(c0, c1) + 0.5 - ox).astype(int) - tc0, 0, tc1 - tc0 - 1)
    masks = np.zeros((r1 - r0, c1 - c0, len(mask_names)), dtype=np.uint8)
    if with_masks:
        for m, name in enumerate(mask_names):
            masks[..., m] = np.asarray(source.array(p.k, name)[sub], dtype=np.uint8)[np.ix_(mr, mc)]
    return SampledTile(offset=(r0 - window[0], c0 - window[2]), values=values, ok=ok, masks=masks)


def _dense(
    t: SampledTile | None, shape: tuple[int, int]
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """A placed tile's values and validity over the whole window (zero / False elsewhere)."""
    values = np.zeros((*shape, N_CHANNELS), dtype=np.float32)
    ok = np.zeros(shape, dtype=bool)
    if t is not None:
        sl = t.region()
        values[sl] = t.values
        ok[sl] = t.ok
    return values, ok


def sample_windows(overlap: Rect, *, block_px: int, per_axis: int = 4) -> list[Rect]:
    """Up to ``per_axis``**2 blocks of ``block_px`` spread evenly over an overlap rect.

    Harmonisation needs the overlap's extent (for the tilts), not every pixel, so
    its cost stays fixed whatever the resolution.
    """
    out: list[Rect] = []
    r0, r1, c0, c1 = overlap
    rows = np.unique(np.linspace(r0, max(r1 - block_px, r0), per_axis).round().astype(int))
    cols = np.unique(np.linspace(c0, max(c1 - block_px, c0), per_axis).round().astype(int))
    for r in rows.tolist():
        for c in cols.tolist():
            out.append((r, min(r + block_px, r1), c, min(c + block_px, c1)))
    return out


def overlap_stats_task(
    source: TileSource,
    pi: Placement,
    pj: Placement,
    overlap: Rect,
    *,
    origin_mm: tuple[float, float],
    pixel_mm: float,
    block_px: int,
) -> OverlapStats:
    """Overlap statistics of a pair, both sampled on the stitched grid (planes removed).

    Computed on 4 x 4 windows of 2 x 2 blocks spread over the overlap
    (``sample_windows``) and merged: 64 block medians, as many as 8 x 8 single
    blocks, but each window decodes one to four 256-px TIFF tiles per map
    instead of one to four per block.
    """
    parts: list[OverlapStats] = []
    for win in sample_windows(overlap, block_px=2 * block_px):
        shape = (win[1] - win[0], win[3] - win[2])
        ti_v, ok_i = _dense(place_tile(source, pi, win, with_masks=False), shape)
        tj_v, ok_j = _dense(place_tile(source, pj, win, with_masks=False), shape)
        parts.append(
            overlap_stats(
                pi.k,
                pj.k,
                color_i=ti_v[..., :3],
                color_j=tj_v[..., :3],
                height_i=ti_v[..., 3],
                height_j=tj_v[..., 3],
                gloss_i=ti_v[..., 4],
                gloss_j=tj_v[..., 4],
                ok=ok_i & ok_j,
                origin_mm=(origin_mm[0] + win[2] * pixel_mm, origin_mm[1] + win[0] * pixel_mm),
                pixel_mm=pixel_mm,
                block_px=block_px,
            )
        )
    return merge_stats(parts)


def merge_stats(parts: list[OverlapStats]) -> OverlapStats:
    """One pair's statistics from those of several regions of its overlap (pixel-weighted)."""
    n = np.array([p.n_px for p in parts], dtype=np.float64)
    w = n / max(float(n.sum()), 1.0)

    def mean3(vals: list[tuple[float, float, float]]) -> tuple[float, float, float]:
        m = (np.array(vals) * w[:, None]).sum(axis=0)
        return float(m[0]), float(m[1]), float(m[2])

    def mean1(vals: list[float]) -> float:
        v = np.array(vals)
        ok = np.isfinite(v) & (n > 0)
        return float((v[ok] * n[ok]).sum() / n[ok].sum()) if ok.any() else float("nan")

    return OverlapStats(
        i=parts[0].i,
        j=parts[0].j,
        n_px=int(n.sum()),
        color_mean_i=mean3([p.color_mean_i for p in parts]),
        color_mean_j=mean3([p.color_mean_j for p in parts]),
        gloss_mean_i=mean1([p.gloss_mean_i for p in parts]),
        gloss_mean_j=mean1([p.gloss_mean_j for p in parts]),
        xy_mm=np.vstack([p.xy_mm for p in parts]),
        dh_um=np.concatenate([p.dh_um for p in parts]),
    )
