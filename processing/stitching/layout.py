"""The tile layout: which tiles exist, where the stage put them, which pairs overlap.

Positions are (row, col) px of each tile's pixel (0, 0) relative to the layout
origin, the world point (min origin x, min origin y) of the present tiles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from processing.stitching.errors import LayoutError
from processing.tile_maps import TileMapsInfo

Rect = tuple[int, int, int, int]  # r0, r1, c0, c1 half-open


@dataclass(frozen=True)
class TileLayout:
    """Present tiles and their stage priors.

    Attributes
    ----------
    infos : tile.json of each present tile, in a fixed order (index = tile number)
    missing : ids of planned tiles with no maps
    pixel_mm : common pixel pitch
    origin_mm : world (x, y) of the layout's (0, 0) corner
    prior_px : (N, 2) float64 stage-prior (row, col) of each tile's pixel (0, 0)
    """

    infos: tuple[TileMapsInfo, ...]
    missing: tuple[str, ...]
    pixel_mm: float
    origin_mm: tuple[float, float]
    prior_px: NDArray[np.float64]

    @property
    def ids(self) -> list[str]:
        """Tile ids in layout order."""
        return [t.tile_id for t in self.infos]

    def shape(self, k: int) -> tuple[int, int]:
        """(rows, cols) of tile ``k``."""
        s = self.infos[k].shape
        return int(s[0]), int(s[1])


def make_layout(infos: list[TileMapsInfo], missing: list[str]) -> TileLayout:
    """Build the layout from the present tiles' tile.json (their origins are the prior)."""
    if not infos:
        raise LayoutError("no tile has maps; nothing to stitch")
    px = infos[0].pixel_mm
    for t in infos:
        if abs(t.pixel_mm - px) > 1e-9 * px:
            raise LayoutError(
                f"tile {t.tile_id}: pixel {t.pixel_mm} mm, tile {infos[0].tile_id} has {px} mm"
            )
    ox = min(t.origin_mm[0] for t in infos)
    oy = min(t.origin_mm[1] for t in infos)
    prior = np.array(
        [((t.origin_mm[1] - oy) / px, (t.origin_mm[0] - ox) / px) for t in infos], dtype=np.float64
    )
    return TileLayout(
        infos=tuple(infos),
        missing=tuple(missing),
        pixel_mm=px,
        origin_mm=(ox, oy),
        prior_px=prior,
    )


def tile_rect(pos: NDArray[np.float64] | tuple[float, float], shape: tuple[int, int]) -> Rect:
    """Integer rect of a tile placed at (rounded) ``pos``."""
    r, c = round(float(pos[0])), round(float(pos[1]))
    return r, r + shape[0], c, c + shape[1]


def intersect(a: Rect, b: Rect) -> Rect | None:
    """Intersection of two rects, or None when empty."""
    r0, r1 = max(a[0], b[0]), min(a[1], b[1])
    c0, c1 = max(a[2], b[2]), min(a[3], b[3])
    return (r0, r1, c0, c1) if r1 > r0 and c1 > c0 else None


def overlapping_pairs(
    positions_px: NDArray[np.float64], layout: TileLayout, *, min_overlap_px: int
) -> list[tuple[int, int, Rect]]:
    """Pairs (i < j) whose rects overlap by at least ``min_overlap_px`` on both axes."""
    out: list[tuple[int, int, Rect]] = []
    n = len(layout.infos)
    rects = [tile_rect(positions_px[k], layout.shape(k)) for k in range(n)]
    for i in range(n):
        for j in range(i + 1, n):
            r = intersect(rects[i], rects[j])
            if r and r[1] - r[0] >= min_overlap_px and r[3] - r[2] >= min_overlap_px:
                out.append((i, j, r))
    return out


def strongest_pairs(
    pairs: list[tuple[int, int, Rect]], *, per_tile: int
) -> list[tuple[int, int, Rect]]:
    """The pairs that are among the ``per_tile`` largest overlaps of either of their tiles."""
    area = {(i, j): (r[1] - r[0]) * (r[3] - r[2]) for i, j, r in pairs}
    best: dict[int, list[tuple[int, int]]] = {}
    for i, j, _ in pairs:
        best.setdefault(i, []).append((i, j))
        best.setdefault(j, []).append((i, j))
    keep: set[tuple[int, int]] = set()
    for ps in best.values():
        keep |= set(sorted(ps, key=lambda p: -area[p])[:per_tile])
    return [p for p in pairs if p[:2] in keep]


def null_window(
    positions_px: NDArray[np.float64],
    layout: TileLayout,
    *,
    away_from: int,
    tile: int,
    size: tuple[int, int],
    margin_px: float,
) -> Rect | None:
    """A window of ``size`` in tile ``tile`` (tile coordinates) far from tile ``away_from``.

    The window, placed by the prior and grown by ``margin_px``, must not meet tile
    ``away_from``; correlating it with a real overlap shows what a false match
    looks like. None when the tile has no such window.
    """
    h, w = size
    th, tw = layout.shape(tile)
    if h > th or w > tw:
        return None
    other = tile_rect(positions_px[away_from], layout.shape(away_from))
    pr, pc = round(float(positions_px[tile][0])), round(float(positions_px[tile][1]))
    m = int(np.ceil(margin_px))
    for r0, c0 in ((0, 0), (0, tw - w), (th - h, 0), (th - h, tw - w)):
        grown = (pr + r0 - m, pr + r0 + h + m, pc + c0 - m, pc + c0 + w + m)
        if intersect(grown, other) is None:
            return r0, r0 + h, c0, c0 + w
    return None
