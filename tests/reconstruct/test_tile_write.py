"""``write_tile`` on a SIMULATED 1/16 tile: the maps on disk record every infilled gloss pixel.

Reconstructed with the as-built rig's geometry (the mask's bookkeeping is under
test, not the calibration); colour is not reconstructed, so a constant grey
stands in for it on disk.
"""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import tifffile
from rig_scenes import Scene

from processing.reconstruct.infill import local_max_infill
from processing.reconstruct.tile_pipeline import (
    GLOSS_PER_PIXEL_FILE,
    ProcessOptions,
    TileCalibration,
    TileProducts,
    reconstruct_tile,
    write_tile,
)
from processing.tile_maps import OPTIONAL_FILES, has_tile_map, read_tile_maps


@pytest.fixture(scope="module")
def written(
    sunflowers_clean: Scene, tmp_path_factory: pytest.TempPathFactory
) -> tuple[TileProducts, Path]:
    scene = sunflowers_clean
    cal = TileCalibration(scene.geometry, scene.sensor, None, "as-built rig")
    products = reconstruct_tile(
        scene.frame,
        tile_id="r00_c00",
        fringes=scene.fringes,
        polarizer_angles=(0.0, 90.0),
        stage_mm=(0.0, 0.0),
        calibration=cal,
    )
    grey = np.full((*products.gloss.shape, 3), 0.5, np.float32)
    folder = tmp_path_factory.mktemp("write_tile") / "r00_c00"
    write_tile(folder, replace(products, color_linear=grey), row=0, col=0, simulated=True)
    return products, folder


def test_the_infilled_mask_on_disk_is_the_pipelines_infilled_set(
    written: tuple[TileProducts, Path], sunflowers_clean: Scene
) -> None:
    products, folder = written
    maps = read_tile_maps(folder)
    assert maps.mask_infilled is not None and maps.mask_infilled.dtype == np.uint8
    assert set(np.unique(maps.mask_infilled)) <= {0, 1}
    infilled = maps.mask_infilled > 0
    np.testing.assert_array_equal(infilled, products.mask_infilled)
    # It contains the normal and shadow masks, and more (lobes off the panel, NaN corrections).
    assert not (((maps.mask_normal > 0) | (maps.mask_shadow > 0)) & ~infilled).any()
    assert not (~np.isfinite(products.gloss_uninfilled) & ~infilled).any()
    assert infilled.sum() > ((maps.mask_normal > 0) | (maps.mask_shadow > 0)).sum()
    # Outside it the gloss on disk is the measured value, and infilling the measured gloss
    # over exactly this mask reproduces the gloss on disk: it is the set that was infilled.
    np.testing.assert_array_equal(maps.gloss[~infilled], products.gloss_uninfilled[~infilled])
    radius = ProcessOptions().infill_radius_full_px * sunflowers_clean.rig.preset.scale
    again = local_max_infill(products.gloss_uninfilled, infilled, radius_px=radius)
    np.testing.assert_array_equal(maps.gloss, again)


def test_a_tile_written_before_the_infilled_mask_still_reads(
    written: tuple[TileProducts, Path], tmp_path: Path
) -> None:
    _, folder = written
    old = tmp_path / "r00_c00"
    shutil.copytree(folder, old, ignore=shutil.ignore_patterns(OPTIONAL_FILES["mask_infilled"]))
    assert has_tile_map(folder, "mask_infilled") and not has_tile_map(old, "mask_infilled")
    new_maps, old_maps = read_tile_maps(folder), read_tile_maps(old)
    assert old_maps.mask_infilled is None
    np.testing.assert_array_equal(old_maps.gloss, new_maps.gloss)
    np.testing.assert_array_equal(old_maps.mask_normal, new_maps.mask_normal)


def test_the_per_pixel_gloss_is_written_beside_the_denoised_one(
    written: tuple[TileProducts, Path],
) -> None:
    products, folder = written
    per_pixel = tifffile.imread(folder / GLOSS_PER_PIXEL_FILE)
    assert per_pixel.dtype == np.float32
    np.testing.assert_array_equal(per_pixel, products.gloss_per_pixel)  # NaN = not measured
    measured = np.isfinite(per_pixel)
    np.testing.assert_array_equal(measured, np.isfinite(products.gloss_uninfilled))
    # The default denoise changed the measured values on disk; the per-pixel ones it kept.
    maps = read_tile_maps(folder)
    keep = measured & ~products.mask_infilled
    assert not np.array_equal(maps.gloss[keep], per_pixel[keep])
