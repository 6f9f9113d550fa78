"""The out-of-core path (tiles on disk, zarr canvas, Dask workers) equals the in-memory one."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import tifffile
from stitch_fixtures import OVERLAP, PARAMS, TILE_PX, truth_for

from processing.stitched_maps import MAP_FILES, open_stitched_maps
from processing.stitching.executors import DaskExecutor, start_client
from processing.stitching.stitch import stitch_folder, stitch_in_memory
from processing.synthetic_tiles import SyntheticScan, cut_tiles, write_synthetic_set
from processing.tile_maps import read_height_exr


@pytest.fixture(scope="module")
def small_scan() -> SyntheticScan:
    truth = truth_for(2, 3, kind="astronaut", seed=5)
    return cut_tiles(
        truth, rows=2, cols=3, tile_px=TILE_PX, overlap=OVERLAP, seed=7, missing=("r01_c02",)
    )


@pytest.fixture(scope="module")
def on_disk(small_scan: SyntheticScan, tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("stitch") / "tiles"
    write_synthetic_set(root, small_scan)
    out = root.parent / "stitched"
    params = PARAMS.model_copy(update={"window_px": 256})
    client = start_client(scheduler=None, workers=2)
    try:
        stitch_folder(root, out, params=params, executor=DaskExecutor(client))
    finally:
        client.close()
    return out


def test_out_of_core_on_dask_equals_in_memory(small_scan: SyntheticScan, on_disk: Path) -> None:
    canvas, _ = stitch_in_memory(small_scan.tiles, missing=small_scan.missing, params=PARAMS)
    maps = open_stitched_maps(on_disk)
    for name in MAP_FILES:
        mem = canvas.arrays[name]
        disk = np.asarray(getattr(maps, name)[...])
        assert disk.shape == mem.shape, name
        if mem.dtype.kind == "f":
            np.testing.assert_array_equal(np.isnan(disk), np.isnan(mem), err_msg=name)
            np.testing.assert_allclose(disk, mem, rtol=0, atol=1e-4, equal_nan=True, err_msg=name)
        else:
            assert np.abs(disk.astype(np.int64) - mem.astype(np.int64)).max() <= 1, name


def test_stitched_output_round_trips_through_open_stitched_maps(on_disk: Path) -> None:
    maps = open_stitched_maps(on_disk)
    assert maps.pixel_mm == pytest.approx(0.1)
    h, w = maps.shape
    assert maps.color_linear.shape == (h, w, 3) and maps.color_linear.dtype == np.uint16
    region = np.asarray(maps.height_um[10:50, 20:90])
    assert region.shape == (40, 70) and region.dtype == np.float32
    assert np.isfinite(region).all()
    info = json.loads((on_disk / "maps.json").read_text())
    assert info["stitch"]["missing_tiles"] == ["r01_c02"]
    report = json.loads((on_disk / info["stitch"]["report"]).read_text())
    assert len(report["pairs"]) >= 3
    assert all("residual_px" in p and "status" in p for p in report["pairs"])


def test_output_is_a_tiled_pyramid_and_height_also_exr(on_disk: Path) -> None:
    maps = open_stitched_maps(on_disk)
    with tifffile.TiffFile(on_disk / "height_um.tif") as tf:
        assert tf.is_bigtiff
        page = tf.pages.first
        assert page.is_tiled and page.tilewidth == 256
        levels = tf.series[0].levels
        assert len(levels) >= 2
        assert levels[1].shape == ((maps.shape[0] + 1) // 2, (maps.shape[1] + 1) // 2)
        res = page.tags["XResolution"].value
        assert res[0] / res[1] == pytest.approx(10.0 / 0.1)
    exr = read_height_exr(on_disk / "height_um.exr")
    np.testing.assert_array_equal(exr, np.asarray(maps.height_um[...]))
    assert not (on_disk / ".canvas.zarr").exists()


def test_windows_equal_whole_map_when_many_tiles_overlap() -> None:
    # 75 % overlap: up to 16 tiles over a pixel, of which 4 are blended (per pixel)
    truth = truth_for(1, 1, kind="astronaut", seed=8)
    scan = cut_tiles(truth, rows=2, cols=4, tile_px=(128, 192), overlap=(0.5, 0.75), seed=9)
    params = PARAMS.model_copy(update={"window_px": 256})
    whole, plan = stitch_in_memory(scan.tiles, params=params, whole=True)
    windowed, _ = stitch_in_memory(scan.tiles, params=params, whole=False)
    assert max(plan.canvas_shape) > 256  # more than one window
    for name in MAP_FILES:
        np.testing.assert_array_equal(whole.arrays[name], windowed.arrays[name], err_msg=name)
