"""One output window: seam-band blending of the tiles whose band reaches it.

Which tiles a window reads is decided from the layout alone (``seams.py``):
a tile is read only where its low-band weight is non-zero, plus the low
band's halo. Pixels where every weighted tile is invalid (its unmeasured
specks, its resampling rim) hand over to the other tiles that cover them, in
order of ownership priority, up to ``blend_tiles``; those are read only over
the holes' bounding boxes, and their value is taken as is (no low band).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from processing.stitching.blending import PlacedTile, SampledTile, blend_two_band, halo_px
from processing.stitching.layout import Rect, intersect
from processing.stitching.seams import TileRect, band_weights, priority, priority_at
from processing.stitching.tasks import MASKS, N_CHANNELS, Placement, place_tile
from processing.stitching.tile_source import TileSource

HAND_OVER_CELL = 256  # px: hand-over reads are grouped per cell of this size


@dataclass(frozen=True)
class WindowResult:
    """Stitched maps of one window (no halo).

    color (h, w, 3) float32 reflectance, height_um / gloss (h, w) float32 (NaN where
    not covered), masks (h, w, M) uint8 (the maps ``mask_names``), coverage (h, w) uint8.
    """

    window: Rect
    color: NDArray[np.float32]
    height_um: NDArray[np.float32]
    gloss: NDArray[np.float32]
    masks: NDArray[np.uint8]
    coverage: NDArray[np.uint8]
    mask_names: tuple[str, ...] = MASKS


def _part(t: SampledTile, sub: Rect) -> Rect:
    """Stitched-grid rect of a sampled tile read over ``sub``."""
    r0, c0 = sub[0] + t.offset[0], sub[2] + t.offset[1]
    return r0, r0 + t.ok.shape[0], c0, c0 + t.ok.shape[1]


def _prio(rect: TileRect, part: Rect, band_px: float) -> NDArray[np.float64]:
    return priority(rect, np.arange(part[0], part[1]), np.arange(part[2], part[3]), band_px)


def _band_tiles(
    source: TileSource,
    placements: list[Placement],
    rects: list[TileRect],
    big: Rect,
    *,
    band_px: float,
    halo: int,
    mask_names: tuple[str, ...],
) -> list[tuple[int, PlacedTile]]:
    """The tiles whose weight is non-zero on ``big`` (index into ``placements``, tile)."""
    bw = band_weights(rects, big, band_px)
    placed: list[tuple[int, PlacedTile]] = []
    for n, idx in enumerate(bw.tiles):
        cov = intersect(rects[idx].covered(), big)
        if cov is None:
            continue
        nz = bw.at(n, cov) > 0
        if not nz.any():
            continue
        rr, cc = np.nonzero(nz.any(axis=1))[0], np.nonzero(nz.any(axis=0))[0]
        # where the weight is non-zero, plus the halo its low band needs
        sub: Rect = (
            max(cov[0] + int(rr[0]) - halo, big[0]),
            min(cov[0] + int(rr[-1]) + 1 + halo, big[1]),
            max(cov[2] + int(cc[0]) - halo, big[2]),
            min(cov[2] + int(cc[-1]) + 1 + halo, big[3]),
        )
        t = place_tile(source, placements[idx], sub, mask_names=mask_names)
        if t is None:
            continue
        part = _part(t, sub)
        wt = bw.at(n, part)
        pr = np.where(wt > 0, _prio(rects[idx], part, band_px), -np.inf)
        placed.append(
            (
                idx,
                PlacedTile(
                    offset=(part[0] - big[0], part[2] - big[2]),
                    values=t.values,
                    ok=t.ok,
                    feather=wt,
                    priority=pr.astype(np.float32),
                    masks=t.masks,
                ),
            )
        )
    return placed


@dataclass(frozen=True)
class HandOver:
    """Values taken as they are at pixels where no weighted tile is valid.

    rows, cols : (n,) int64 pixel indices on the blended region
    values : (n, C) float32; masks : (n, M) uint8
    """

    rows: NDArray[np.int64]
    cols: NDArray[np.int64]
    values: NDArray[np.float32]
    masks: NDArray[np.uint8]


def _hand_over(
    source: TileSource,
    placements: list[Placement],
    rects: list[TileRect],
    need: NDArray[np.bool_],
    big: Rect,
    *,
    known_invalid: list[tuple[int, PlacedTile]],
    band_px: float,
    ranks: int,
    mask_names: tuple[str, ...],
) -> list[HandOver]:
    """Values for the pixels (``need``, on ``big``) where no weighted tile is valid.

    Each pixel takes the first valid tile among the ``ranks`` highest-priority
    tiles that cover it (tiles already read and invalid there are passed over);
    the next rank is read only where the previous is invalid. A tile is read
    once per rank and per ``HAND_OVER_CELL`` cell of the grid, over the bounding
    box of its pixels there.
    """
    ys, xs = np.nonzero(need)
    rows, cols = ys + big[0], xs + big[2]
    prio = np.stack([priority_at(r, rows, cols, band_px) for r in rects])
    for f, kt in known_invalid:
        r0, c0 = kt.offset
        inside = (ys >= r0) & (ys < r0 + kt.ok.shape[0]) & (xs >= c0) & (xs < c0 + kt.ok.shape[1])
        idx = np.nonzero(inside)[0]
        bad = ~kt.ok[ys[idx] - r0, xs[idx] - c0]
        prio[f, idx[bad]] = -np.inf
    cell = (rows // HAND_OVER_CELL) * (1 << 20) + cols // HAND_OVER_CELL
    todo = np.ones(rows.size, dtype=bool)
    out: list[HandOver] = []
    for _ in range(ranks):
        todo &= np.isfinite(prio).any(axis=0)
        if not todo.any():
            break
        cand = np.argmax(prio, axis=0)
        for f in np.unique(cand[todo]).tolist():
            for key in np.unique(cell[todo & (cand == f)]).tolist():
                m = np.nonzero(todo & (cand == f) & (cell == key))[0]
                prio[f, m] = -np.inf
                sub: Rect = (
                    int(rows[m].min()),
                    int(rows[m].max()) + 1,
                    int(cols[m].min()),
                    int(cols[m].max()) + 1,
                )
                t = place_tile(source, placements[f], sub, mask_names=mask_names)
                if t is None:
                    continue
                part = _part(t, sub)
                inside = (
                    (rows[m] >= part[0])
                    & (rows[m] < part[1])
                    & (cols[m] >= part[2])
                    & (cols[m] < part[3])
                )
                m = m[inside]
                pr, pc = rows[m] - part[0], cols[m] - part[2]
                ok = t.ok[pr, pc]
                m, pr, pc = m[ok], pr[ok], pc[ok]
                if m.size == 0:
                    continue
                todo[m] = False
                out.append(HandOver(ys[m], xs[m], t.values[pr, pc], t.masks[pr, pc]))
    return out


def blend_window_task(
    source: TileSource,
    placements: list[Placement],
    window: Rect,
    *,
    canvas_shape: tuple[int, int],
    sigma_px: float,
    band_px: float,
    blend_tiles: int = 4,
    mask_names: tuple[str, ...] = MASKS,
) -> WindowResult:
    """Stitch one window: the tiles whose seam band reaches it, blended, cropped.

    Parameters
    ----------
    placements
        Every tile that covers ``window`` grown by the halo and ``seams.reach_px``
        (ownership there decides the weights inside).
    band_px
        Seam band width, px (``seams.seam_band_px``).
    blend_tiles
        How many tiles (by ownership priority) a hole pixel may hand over to.
    mask_names
        The tile masks carried (from the tile that gives each pixel its detail).
    """
    halo = halo_px(sigma_px)
    r0, r1, c0, c1 = window
    big: Rect = (
        max(r0 - halo, 0),
        min(r1 + halo, canvas_shape[0]),
        max(c0 - halo, 0),
        min(c1 + halo, canvas_shape[1]),
    )
    shape = (big[1] - big[0], big[3] - big[2])
    rects = [TileRect(p.origin_px, p.shape) for p in placements]
    band = _band_tiles(
        source, placements, rects, big, band_px=band_px, halo=halo, mask_names=mask_names
    )
    values, masks, cov = blend_two_band(
        [t for _, t in band],
        sigma_px=sigma_px,
        n_channels=N_CHANNELS,
        n_masks=len(mask_names),
        shape=shape,
    )
    sl = (slice(r0 - big[0], r1 - big[0]), slice(c0 - big[2], c1 - big[2]))
    # the tiles of the band are blended only where one of them is valid (coverage)
    need = np.zeros(shape, dtype=bool)
    need[sl] = cov[sl] == 0
    if need.any():
        for ho in _hand_over(
            source,
            placements,
            rects,
            need,
            big,
            known_invalid=band,
            band_px=band_px,
            ranks=blend_tiles,
            mask_names=mask_names,
        ):
            values[ho.rows, ho.cols] = ho.values
            masks[ho.rows, ho.cols] = ho.masks
            cov[ho.rows, ho.cols] = 1
    v = values[sl]
    cv = cov[sl]
    hole = cv == 0
    height = np.where(hole, np.nan, v[..., 3]).astype(np.float32)
    gloss = np.where(hole, np.nan, v[..., 4]).astype(np.float32)
    return WindowResult(
        window=window,
        color=np.ascontiguousarray(v[..., :3]),
        height_um=height,
        gloss=gloss,
        masks=np.ascontiguousarray(masks[sl]),
        coverage=np.ascontiguousarray(cv),
        mask_names=mask_names,
    )
