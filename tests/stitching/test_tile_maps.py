"""The per-tile maps format: exact round trip, EXR = TIFF height, strict tile.json."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from stitch_fixtures import OVERLAP, truth_for

from processing.synthetic_tiles import cut_tiles, write_synthetic_set
from processing.tile_maps import (
    FILES,
    HEIGHT_EXR,
    TileMapsError,
    present_tiles,
    read_height_exr,
    read_tile_info,
    read_tile_maps,
    read_tile_maps_set_info,
)


@pytest.fixture(scope="module")
def tile_set(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    truth = truth_for(1, 2, kind="astronaut", seed=2)
    scan = cut_tiles(
        truth, rows=1, cols=2, tile_px=(256, 384), overlap=OVERLAP, seed=3, color_dtype="float32"
    )
    root = tmp_path_factory.mktemp("tm") / "set"
    write_synthetic_set(root, scan)
    return root, scan


def test_tile_maps_round_trip_exactly(tile_set: tuple[Path, object]) -> None:
    root, scan = tile_set
    for tile in scan.tiles:  # type: ignore[attr-defined]
        back = read_tile_maps(root / tile.info.tile_id)
        assert back.info == tile.info
        assert back.info.simulated
        for name in FILES:
            np.testing.assert_array_equal(getattr(back, name), getattr(tile, name), err_msg=name)
        assert back.color_linear.dtype == np.float32


def test_height_exr_holds_the_same_values_as_the_tiff(tile_set: tuple[Path, object]) -> None:
    root, scan = tile_set
    tile = scan.tiles[0]  # type: ignore[attr-defined]
    exr = read_height_exr(root / tile.info.tile_id / HEIGHT_EXR)
    np.testing.assert_array_equal(exr, tile.height_um)


def test_set_index_lists_planned_tiles_and_finds_missing(tile_set: tuple[Path, object]) -> None:
    root, _ = tile_set
    info = read_tile_maps_set_info(root)
    assert [t.tile_id for t in info.planned] == ["r00_c00", "r00_c01"]
    present, missing = present_tiles(root, info)
    assert present == ["r00_c00", "r00_c01"] and missing == []


def test_unknown_key_in_tile_json_is_refused_naming_file_and_key(
    tile_set: tuple[Path, object], tmp_path: Path
) -> None:
    root, _ = tile_set
    src = root / "r00_c00" / "tile.json"
    data = json.loads(src.read_text())
    data["stage_speed"] = 3
    bad = tmp_path / "r00_c00"
    bad.mkdir()
    (bad / "tile.json").write_text(json.dumps(data))
    with pytest.raises(TileMapsError, match=r"tile\.json: key 'stage_speed'"):
        read_tile_info(bad)


def test_map_of_the_wrong_shape_is_refused(tile_set: tuple[Path, object], tmp_path: Path) -> None:
    import shutil

    import tifffile

    root, _ = tile_set
    copy = tmp_path / "r00_c01"
    shutil.copytree(root / "r00_c01", copy)
    tifffile.imwrite(copy / FILES["gloss"], np.zeros((10, 10), dtype=np.float32))
    with pytest.raises(TileMapsError, match=r"gloss\.tif shape \(10, 10\)"):
        read_tile_maps(copy)


def test_region_reader_equals_whole_map_reads(tile_set: tuple[Path, object]) -> None:
    import pickle

    from processing.stitching.tile_source import FolderTileSource, TiffRegions

    root, scan = tile_set
    tile = scan.tiles[1]  # type: ignore[attr-defined]
    source = FolderTileSource.open(root, [tile.info.tile_id])
    rng = np.random.default_rng(0)
    for name in ("color_linear", "height_um", "valid"):
        arr = source.array(0, name)
        assert isinstance(arr, TiffRegions)
        whole = getattr(tile, name)
        np.testing.assert_array_equal(arr[...], whole)
        for _ in range(20):  # regions straddling the 256-px TIFF tiles, clipped at the edges
            r0, c0 = int(rng.integers(0, 250)), int(rng.integers(0, 380))
            r1, c1 = r0 + int(rng.integers(1, 300)), c0 + int(rng.integers(1, 300))
            np.testing.assert_array_equal(arr[r0:r1, c0:c1], whole[r0:r1, c0:c1])
    # a pickled source (as sent to a Dask worker) carries no open files
    assert pickle.loads(pickle.dumps(source)).opened() == {}
