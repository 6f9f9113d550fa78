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

import cv2
import numpy as np
from numpy.typing import NDArray

from processing.stitching.blending import PlacedTile, blend_two_band, halo_px
from processing.stitching.layout import Rect
from processing.stitching.seams import TileRect, band_weights, priority
from processing.stitching.tasks import N_CHANNELS, N_MASKS, Placement, SampledTile, place_tile
from processing.stitching.tile_source import TileSource


@dataclass(frozen=True)
class WindowResult:
    """Stitched maps of one window (no halo).

    color (h, w, 3) float32 reflectance, height_um / gloss (h, w) float32 (NaN where
    not covered), masks (h, w, 2) uint8 [normal, shadow], coverage (h, w) uint8.
    """

    window: Rect
    color: NDArray[np.float32]
    height_um: NDArray[np.float32]
    gloss: NDArray[np.float32]
    masks: NDArray[np.uint8]
    coverage: NDArray[np.uint8]


def _intersect(a: Rect, b: Rect) -> Rect | None:
    r0, r1, c0, c1 = max(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), min(a[3], b[3])
    return (r0, r1, c0, c1) if r1 > r0 and c1 > c0 else None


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
) -> list[PlacedTile]:
    bw = band_weights(rects, big, band_px)
    placed: list[PlacedTile] = []
    for n, idx in enumerate(bw.tiles):
        cov = _intersect(rects[idx].covered(), big)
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
        t = place_tile(source, placements[idx], sub)
        if t is None:
            continue
        part = _part(t, sub)
        wt = bw.at(n, part)
        pr = np.where(wt > 0, _prio(rects[idx], part, band_px), -np.inf)
        placed.append(
            PlacedTile(
                offset=(part[0] - big[0], part[2] - big[2]),
                values=t.values,
                ok=t.ok,
                feather=wt,
                priority=pr.astype(np.float32),
                masks=t.masks,
            )
        )
    return placed


def _hand_over(
    source: TileSource,
    placements: list[Placement],
    rects: list[TileRect],
    need: NDArray[np.bool_],
    big: Rect,
    *,
    band_px: float,
    ranks: int,
) -> list[PlacedTile]:
    """Tiles read over the pixels (``need``, on ``big``) where no weighted tile is valid.

    Each pixel takes the first valid tile among the ``ranks`` highest-priority
    tiles that cover it; the next rank is read only where the previous is invalid.
    """
    out: list[PlacedTile] = []
    n_cc, labels, stats, _ = cv2.connectedComponentsWithStats(need.astype(np.uint8), connectivity=8)
    for c in range(1, n_cc):
        x, y, w, h = (int(v) for v in stats[c, :4])
        box: Rect = (big[0] + y, big[0] + y + h, big[2] + x, big[2] + x + w)
        todo = labels[y : y + h, x : x + w] == c
        prio = np.stack([_prio(r, box, band_px) for r in rects])
        for _ in range(ranks):
            todo &= np.isfinite(prio).any(axis=0)
            if not todo.any():
                break
            cand = np.argmax(prio, axis=0)
            for f in np.unique(cand[todo]).tolist():
                m = todo & (cand == f)
                rr, cc = np.nonzero(m.any(axis=1))[0], np.nonzero(m.any(axis=0))[0]
                sub: Rect = (
                    box[0] + int(rr[0]),
                    box[0] + int(rr[-1]) + 1,
                    box[2] + int(cc[0]),
                    box[2] + int(cc[-1]) + 1,
                )
                prio[f][m] = -np.inf
                t = place_tile(source, placements[f], sub)
                if t is None:
                    continue
                part = _part(t, sub)
                mine = (
                    m[part[0] - box[0] : part[1] - box[0], part[2] - box[2] : part[3] - box[2]]
                    & t.ok
                )
                if not mine.any():
                    continue
                tr = (
                    slice(part[0] - box[0], part[1] - box[0]),
                    slice(part[2] - box[2], part[3] - box[2]),
                )
                todo[tr] &= ~mine
                out.append(
                    PlacedTile(
                        offset=(part[0] - big[0], part[2] - big[2]),
                        values=t.values,
                        ok=t.ok,
                        feather=np.zeros(t.ok.shape, dtype=np.float32),
                        priority=np.where(mine, 0.0, -np.inf).astype(np.float32),
                        masks=t.masks,
                    )
                )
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
    placed = _band_tiles(source, placements, rects, big, band_px=band_px, halo=halo)
    wsum = np.zeros(shape, dtype=np.float32)
    for t in placed:
        wsum[t.region()] += np.where(t.ok, t.feather, 0.0)
    sl = (slice(r0 - big[0], r1 - big[0]), slice(c0 - big[2], c1 - big[2]))
    need = np.zeros(shape, dtype=bool)
    need[sl] = wsum[sl] == 0
    if need.any():
        placed += _hand_over(
            source, placements, rects, need, big, band_px=band_px, ranks=blend_tiles
        )
    values, masks, cov = blend_two_band(
        placed, sigma_px=sigma_px, n_channels=N_CHANNELS, n_masks=N_MASKS, shape=shape
    )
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
    )
