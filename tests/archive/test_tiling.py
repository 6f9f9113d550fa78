"""The tile grid covers the painting with at least the requested overlap, in serpentine order."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from processing.archive.errors import TilingError
from processing.archive.tiling import extent_covered, parse_tile_id, plan_tile_grid, tile_id


@settings(max_examples=200, deadline=None)
@given(
    width=st.floats(10.0, 2000.0),
    height=st.floats(10.0, 2000.0),
    overlap=st.floats(0.0, 0.9),
)
def test_grid_covers_the_area_with_at_least_the_overlap(
    width: float, height: float, overlap: float
) -> None:
    g = plan_tile_grid(
        x0_mm=5.0, y0_mm=-3.0, width_mm=width, height_mm=height,
        tile_width_mm=180.0, tile_height_mm=100.0, overlap=overlap,
    )  # fmt: skip
    xs = sorted({t.x_mm for t in g.tiles})
    ys = sorted({t.y_mm for t in g.tiles})
    assert len(g.tiles) == g.rows * g.cols
    assert xs[0] - 90.0 <= 5.0 + 1e-6 and xs[-1] + 90.0 >= 5.0 + width - 1e-6
    assert ys[0] - 50.0 <= -3.0 + 1e-6 and ys[-1] + 50.0 >= -3.0 + height - 1e-6
    if g.cols > 1:
        assert 1.0 - g.step_x_mm / 180.0 >= overlap - 1e-9
    if g.rows > 1:
        assert 1.0 - g.step_y_mm / 100.0 >= overlap - 1e-9
    # fewest tiles: one column fewer could not cover the width
    if g.cols > 1:
        assert extent_covered(g.cols - 1, 180.0, overlap) < width


def test_serpentine_order_never_jumps_back_across_the_painting() -> None:
    g = plan_tile_grid(
        x0_mm=0.0, y0_mm=0.0, width_mm=300.0, height_mm=400.0,
        tile_width_mm=180.0, tile_height_mm=100.0, overlap=0.3,
    )  # fmt: skip
    order = [(t.row, t.col) for t in g.tiles]
    assert order[: 2 * g.cols] == [(0, c) for c in range(g.cols)] + [
        (1, c) for c in reversed(range(g.cols))
    ]
    assert [t.index for t in g.tiles] == list(range(len(g.tiles)))
    for a, b in zip(g.tiles, g.tiles[1:], strict=False):
        assert abs(a.row - b.row) + abs(a.col - b.col) == 1


def test_sunflowers_sized_painting_takes_2_by_6_tiles_of_180_by_100_mm() -> None:
    """30 x 40 cm at 30 % overlap. (The paper used 42 tiles: its usable tile was smaller.)"""
    g = plan_tile_grid(
        x0_mm=0.0, y0_mm=0.0, width_mm=300.0, height_mm=400.0,
        tile_width_mm=180.0, tile_height_mm=100.0, overlap=0.3,
    )  # fmt: skip
    assert (g.cols, g.rows) == (2, 6)


def test_impossible_plans_are_refused() -> None:
    with pytest.raises(TilingError, match="overlap"):
        plan_tile_grid(
            x0_mm=0, y0_mm=0, width_mm=300, height_mm=200,
            tile_width_mm=180, tile_height_mm=100, overlap=1.0,
        )  # fmt: skip
    with pytest.raises(TilingError, match="cannot cover"):
        plan_tile_grid(
            x0_mm=0, y0_mm=0, width_mm=600, height_mm=200,
            tile_width_mm=180, tile_height_mm=100, overlap=0.3, cols=2, rows=2,
        )  # fmt: skip


def test_tile_ids_round_trip() -> None:
    assert tile_id(3, 12) == "r03_c12"
    assert parse_tile_id("r03_c12") == (3, 12)
    for bad in ("r3_c12", "r03c12", "x03_c12", "r03_c1a", "r003_c12"):
        assert parse_tile_id(bad) is None
