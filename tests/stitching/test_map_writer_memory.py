"""The pyramidal TIFF writer's memory does not grow with the map (tifffile's buffer is bounded)."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import numpy as np
import tifffile
import zarr

from processing.stitched_maps import TIFF_WRITE_BUFFER_BYTES, write_pyramidal_tiff


def test_writing_a_map_holds_far_less_than_the_map(tmp_path: Path) -> None:
    h, w = 12288, 1024  # 72 MiB of uint16 RGB, read in strips of 256 rows (1.5 MiB)
    arr = zarr.create_array(
        str(tmp_path / "color"), shape=(h, w, 3), chunks=(256, 256, 3), dtype=np.uint16
    )
    for r in range(0, h, 1024):
        # noise, like the measured maps: zlib is slower than reading, so tiles queue up
        block = np.random.default_rng(r).integers(0, 65536, (1024, w, 3), dtype=np.uint16)
        arr[r : r + 1024] = block
    map_bytes = h * w * 3 * 2
    tracemalloc.start()
    try:
        write_pyramidal_tiff(
            tmp_path / "color.tif", [arr], pixel_mm=0.025, unit="reflectance*65535", name="c"
        )
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    # tifffile's default batch (512 MiB) would hold every tile of this map at once
    assert map_bytes > TIFF_WRITE_BUFFER_BYTES * 2
    assert peak < map_bytes / 2, (
        f"peak {peak / 2**20:.1f} MiB for a {map_bytes / 2**20:.0f} MiB map"
    )
    with tifffile.TiffFile(tmp_path / "color.tif") as tif:
        back = tif.pages[0].asarray()
    np.testing.assert_array_equal(back[::97], arr[::97])
