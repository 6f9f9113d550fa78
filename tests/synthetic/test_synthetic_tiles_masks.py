"""Synthetic tile sets carry the pipeline's mask_infilled: normal | shadow | unmeasured."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from processing.synthetic.paintings import make_painting
from processing.synthetic_tiles import (
    TileDegradation,
    cut_tiles,
    painting_shape_for,
    write_synthetic_set,
)
from processing.tile_maps import has_tile_map, read_tile_maps

PIXEL_MM = 0.1
TILE_PX = (256, 384)
OVERLAP = 0.3


def test_synthetic_tiles_write_mask_infilled_as_normal_shadow_and_unmeasured(
    tmp_path: Path,
) -> None:
    # sunflowers: impasto steep enough for both normal and shadow masks at 0.1 mm
    h, w = painting_shape_for(1, 2, TILE_PX, OVERLAP, margin_px=11)
    truth = make_painting(
        "sunflowers", size_mm=(w * PIXEL_MM, h * PIXEL_MM), pixel_mm=PIXEL_MM, seed=2
    )
    deg = TileDegradation(dropout_fraction=0.01)  # enough unmeasured discs to see them
    scan = cut_tiles(truth, rows=1, cols=2, tile_px=TILE_PX, overlap=OVERLAP, degradation=deg)
    write_synthetic_set(tmp_path / "set", scan)
    for tile in scan.tiles:
        folder = tmp_path / "set" / tile.info.tile_id
        assert has_tile_map(folder, "mask_infilled")
        back = read_tile_maps(folder)
        assert back.mask_infilled is not None and back.mask_infilled.dtype == np.uint8
        infilled = back.mask_infilled > 0
        normal, shadow, measured = back.mask_normal > 0, back.mask_shadow > 0, back.valid > 0
        np.testing.assert_array_equal(infilled, normal | shadow | ~measured)
        # each part is present, so the union is not one mask under another name
        assert normal.any() and shadow.any() and (~measured).any()
        assert (infilled & ~normal & ~shadow).any() and (infilled & measured).any()
