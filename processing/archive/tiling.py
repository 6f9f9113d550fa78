"""Tile-grid planning shared by the edge's scan planner and the simulator.

Tiles are the 3D module's field of view, laid over the painting with at least
the requested overlap, centred on it and visited in serpentine order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from processing.archive.errors import TilingError


@dataclass(frozen=True)
class PlannedTile:
    """One tile: its grid position, its capture order and the stage position of its centre (mm)."""

    tile_id: str
    row: int
    col: int
    index: int
    x_mm: float
    y_mm: float


@dataclass(frozen=True)
class TileGrid:
    """A rows x cols grid of tiles of ``tile_width_mm`` x ``tile_height_mm``.

    ``step_x_mm`` / ``step_y_mm`` are the centre-to-centre distances, so the real
    overlap along x is ``1 - step_x_mm / tile_width_mm`` (at least the requested one).
    ``tiles`` is in capture order.
    """

    rows: int
    cols: int
    tile_width_mm: float
    tile_height_mm: float
    overlap: float
    step_x_mm: float
    step_y_mm: float
    tiles: tuple[PlannedTile, ...]

    def by_id(self, tile_id: str) -> PlannedTile:
        """The tile called ``tile_id``; ``TilingError`` when the grid has none."""
        for t in self.tiles:
            if t.tile_id == tile_id:
                return t
        raise TilingError(f"tile {tile_id!r} is not in the {self.rows} x {self.cols} grid")


def tile_id(row: int, col: int) -> str:
    """The archive's name of the tile at (row, col): ``r{row:02d}_c{col:02d}``."""
    return f"r{row:02d}_c{col:02d}"


def parse_tile_id(name: str) -> tuple[int, int] | None:
    """(row, col) of a name made by ``tile_id``, or None for any other name."""
    if len(name) < 7 or name[0] != "r" or "_c" not in name:
        return None
    r, _, c = name[1:].partition("_c")
    if not (r.isdigit() and c.isdigit()) or len(r) < 2 or len(c) < 2:
        return None
    row, col = int(r), int(c)
    return (row, col) if tile_id(row, col) == name else None


def tiles_needed(extent_mm: float, tile_mm: float, overlap: float) -> int:
    """How many tiles of ``tile_mm`` cover ``extent_mm`` with at least ``overlap``."""
    _check(tile_mm, overlap)
    if extent_mm <= tile_mm + 1e-9:
        return 1
    return math.ceil((extent_mm - tile_mm) / (tile_mm * (1.0 - overlap)) - 1e-9) + 1


def extent_covered(n_tiles: int, tile_mm: float, overlap: float) -> float:
    """The length that ``n_tiles`` tiles cover when they overlap by exactly ``overlap``."""
    _check(tile_mm, overlap)
    if n_tiles < 1:
        raise TilingError(f"need at least one tile, got {n_tiles}")
    return tile_mm + (n_tiles - 1) * tile_mm * (1.0 - overlap)


def _check(tile_mm: float, overlap: float) -> None:
    if not tile_mm > 0:
        raise TilingError(f"tile size must be positive, got {tile_mm} mm")
    if not 0.0 <= overlap < 1.0:
        raise TilingError(f"overlap must be in [0, 1), got {overlap}")


def _centres(start: float, extent: float, tile: float, n: int) -> list[float]:
    if n == 1:
        return [start + extent / 2.0]
    span = max(extent, tile)
    first = start + (extent - span) / 2.0 + tile / 2.0
    step = (span - tile) / (n - 1)
    return [first + k * step for k in range(n)]


def plan_tile_grid(
    *,
    x0_mm: float,
    y0_mm: float,
    width_mm: float,
    height_mm: float,
    tile_width_mm: float,
    tile_height_mm: float,
    overlap: float,
    cols: int | None = None,
    rows: int | None = None,
) -> TileGrid:
    """Plan tiles covering the rectangle [x0, x0 + width] x [y0, y0 + height] (world mm).

    Parameters
    ----------
    x0_mm, y0_mm, width_mm, height_mm : float
        The area to cover (the painting), in world millimetres.
    tile_width_mm, tile_height_mm : float
        One tile's footprint on the painting.
    overlap : float
        Minimum fraction of a tile shared with its neighbour, in [0, 1).
    cols, rows : int, optional
        Force the grid size; refused when it cannot cover the area with ``overlap``.

    Returns
    -------
    TileGrid
        Row 0 is the top (smallest y); even rows run left to right, odd rows
        right to left, so the gantry never makes a long return move.
    """
    if width_mm <= 0 or height_mm <= 0:
        raise TilingError(f"area must be positive, got {width_mm} x {height_mm} mm")
    need_c = tiles_needed(width_mm, tile_width_mm, overlap)
    need_r = tiles_needed(height_mm, tile_height_mm, overlap)
    n_c = need_c if cols is None else cols
    n_r = need_r if rows is None else rows
    if n_c < need_c or n_r < need_r:
        raise TilingError(
            f"{n_c} x {n_r} tiles cannot cover {width_mm:.1f} x {height_mm:.1f} mm with "
            f"{overlap:.0%} overlap; need at least {need_c} x {need_r}"
        )
    xs = _centres(x0_mm, width_mm, tile_width_mm, n_c)
    ys = _centres(y0_mm, height_mm, tile_height_mm, n_r)
    tiles: list[PlannedTile] = []
    for r in range(n_r):
        order = range(n_c) if r % 2 == 0 else range(n_c - 1, -1, -1)
        for c in order:
            tiles.append(PlannedTile(tile_id(r, c), r, c, len(tiles), xs[c], ys[r]))
    step_x = xs[1] - xs[0] if n_c > 1 else 0.0
    step_y = ys[1] - ys[0] if n_r > 1 else 0.0
    return TileGrid(
        rows=n_r,
        cols=n_c,
        tile_width_mm=tile_width_mm,
        tile_height_mm=tile_height_mm,
        overlap=overlap,
        step_x_mm=step_x,
        step_y_mm=step_y,
        tiles=tuple(tiles),
    )
