"""A window reads only the tiles in its blend; the writer's threads change no byte."""

from __future__ import annotations

import filecmp
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from scipy.ndimage import gaussian_filter
from stitch_fixtures import PARAMS, truth_for

from processing.stitched_maps import MAP_DTYPES, MAP_FILES, write_stitched_maps_streamed
from processing.stitching.blending import TRUNCATE, feather_and_priority, halo_px, low_band
from processing.stitching.executors import InlineExecutor
from processing.stitching.layout import make_layout
from processing.stitching.plan import placements_for, plan_stitch, windows
from processing.stitching.tasks import blend_window_task
from processing.stitching.tile_source import MemoryTileSource
from processing.synthetic_tiles import cut_tiles
from processing.tile_maps import TileMapsInfo


@dataclass
class ReadLog:
    """A real in-memory tile source that also notes which tiles' maps were read."""

    source: MemoryTileSource
    read: set[int] = field(default_factory=set)

    def info(self, k: int) -> TileMapsInfo:
        return self.source.info(k)

    def array(self, k: int, name: str) -> Any:
        self.read.add(k)
        return self.source.array(k, name)


def test_tiles_outside_the_blend_footprint_are_not_read() -> None:
    # 75 % overlap along columns: many tiles reach each window, only the 4 nearest
    # their centre at some pixel (ties included) take part
    truth = truth_for(1, 1, kind="astronaut", seed=8)
    scan = cut_tiles(truth, rows=2, cols=4, tile_px=(128, 192), overlap=(0.5, 0.75), seed=9)
    source = MemoryTileSource(tuple(scan.tiles))
    plan = plan_stitch(
        source,
        make_layout([t.info for t in scan.tiles], []),
        params=PARAMS,
        executor=InlineExecutor(),
    )
    halo = halo_px(PARAMS.sigma_px)
    skipped = 0
    for w in windows(plan.canvas_shape, 64):
        reach = placements_for(plan, w, halo)
        big = (
            max(w[0] - halo, 0),
            min(w[1] + halo, plan.canvas_shape[0]),
            max(w[2] - halo, 0),
            min(w[3] + halo, plan.canvas_shape[1]),
        )
        # brute force: each reaching tile's priority over the whole haloed window
        prio = np.full((len(reach), big[1] - big[0], big[3] - big[2]), -np.inf)
        for n, p in enumerate(reach):
            _, pr = feather_and_priority(
                origin_px=p.origin_px, tile_shape=p.shape, window=big, ramp_px=(1, 1)
            )
            r = np.arange(big[0], big[1]) + 0.5 - p.origin_px[0]
            c = np.arange(big[2], big[3]) + 0.5 - p.origin_px[1]
            inside = ((r >= 0) & (r < p.shape[0]))[:, None] & ((c >= 0) & (c < p.shape[1]))[None]
            prio[n][inside] = pr[inside]
        kth = np.sort(prio, axis=0)[::-1][min(PARAMS.blend_tiles, len(reach)) - 1]
        taking_part = {
            p.k for n, p in enumerate(reach) if ((prio[n] >= kth) & np.isfinite(prio[n])).any()
        }
        log = ReadLog(source)
        blend_window_task(
            log,
            reach,
            w,
            canvas_shape=plan.canvas_shape,
            sigma_px=PARAMS.sigma_px,
            ramp_px=plan.ramp_px,
            blend_tiles=PARAMS.blend_tiles,
        )
        assert log.read <= taking_part, w
        skipped += len(reach) - len(log.read)
    assert skipped > 0  # the layout does have tiles that reach a window without taking part


def test_writer_threads_change_no_byte(tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    h, w = 700, 900  # two pyramid levels, partial edge tiles
    arrays = {}
    for name, kind in MAP_DTYPES.items():
        dtype: np.dtype[Any] = np.dtype(str(kind))
        shape = (h, w, 3) if name == "color_linear" else (h, w)
        if dtype.kind == "f":
            data = rng.normal(0, 5, shape).astype(dtype)
            data[:40, :60] = np.nan
        else:
            data = rng.integers(0, 2 if dtype == np.uint8 else 65536, shape).astype(dtype)
        arrays[name] = zarr.create_array(
            str(tmp_path / "canvas" / name),
            shape=shape,
            chunks=(256, 256, 3)[: len(shape)],
            dtype=dtype,
        )
        arrays[name][:] = data
    for threads in (1, 2):
        write_stitched_maps_streamed(
            tmp_path / f"out{threads}", painting="p", pixel_mm=0.1, arrays=arrays, threads=threads
        )
    for f in [*MAP_FILES.values(), "height_um.exr", "maps.json"]:
        assert filecmp.cmp(tmp_path / "out1" / f, tmp_path / "out2" / f, shallow=False), f


def test_low_band_equals_scipy_normalised_gaussian_to_float32_rounding() -> None:
    rng = np.random.default_rng(2)
    values = rng.normal(0, 50, (300, 200, 5)).astype(np.float32)
    ok = rng.random((300, 200)) > 0.1
    values[~ok] = 0.0
    okf = ok.astype(np.float32)
    den = gaussian_filter(okf, 4.0, mode="constant", truncate=TRUNCATE)
    num = gaussian_filter(values * okf[..., None], (4.0, 4.0, 0), mode="constant", truncate=4.0)
    ref = np.where(den[..., None] > 1e-6, num / np.maximum(den, 1e-6)[..., None], 0.0)
    got = low_band(values, ok, 4.0)
    assert got.dtype == np.float32
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-6 * float(np.abs(ref).max()))
