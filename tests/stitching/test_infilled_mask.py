"""The tiles' optional mask_infilled is stitched when every tile has it; sets without it stitch."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
from stitch_fixtures import OVERLAP, PARAMS, TILE_PX, truth_for

from processing.stitched_maps import open_stitched_maps
from processing.stitching.stitch import stitch_folder, stitch_in_memory
from processing.synthetic_tiles import SyntheticScan, cut_tiles, write_synthetic_set


def _scan(with_infilled: bool) -> SyntheticScan:
    truth = truth_for(1, 2, kind="astronaut", seed=5)
    scan = cut_tiles(truth, rows=1, cols=2, tile_px=TILE_PX, overlap=OVERLAP, seed=7)
    if not with_infilled:  # as a set written before mask_infilled existed
        return replace(scan, tiles=[replace(t, mask_infilled=None) for t in scan.tiles])
    # a mask that depends on the painting only (its slope), so the tiles agree on it
    tiles = [replace(t, mask_infilled=t.mask_normal.copy()) for t in scan.tiles]
    return replace(scan, tiles=tiles)


def test_mask_infilled_is_stitched_from_the_chosen_tile(tmp_path: Path) -> None:
    scan = _scan(with_infilled=True)
    canvas, _ = stitch_in_memory(scan.tiles, params=PARAMS, whole=False)
    # carried like mask_normal (same chosen tile, nearest source pixel): identical
    np.testing.assert_array_equal(canvas.arrays["mask_infilled"], canvas.arrays["mask_normal"])
    assert canvas.arrays["mask_infilled"].any()
    write_synthetic_set(tmp_path / "tiles", scan)
    stitch_folder(tmp_path / "tiles", tmp_path / "out", params=PARAMS, exr_height=False)
    maps = open_stitched_maps(tmp_path / "out")
    assert maps.mask_infilled is not None
    np.testing.assert_array_equal(
        np.asarray(maps.mask_infilled[...]), canvas.arrays["mask_infilled"]
    )
    assert maps.info["files"]["mask_infilled"] == "mask_infilled.tif"


def test_tiles_without_mask_infilled_still_stitch_without_it(tmp_path: Path) -> None:
    scan = _scan(with_infilled=False)
    assert all(t.mask_infilled is None for t in scan.tiles)
    write_synthetic_set(tmp_path / "tiles", scan)
    stitch_folder(tmp_path / "tiles", tmp_path / "out", params=PARAMS, exr_height=False)
    maps = open_stitched_maps(tmp_path / "out")
    assert maps.mask_infilled is None
    assert not (tmp_path / "out" / "mask_infilled.tif").exists()
    assert "mask_infilled" not in maps.info["files"]
