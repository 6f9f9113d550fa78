"""A window reads only the tiles whose seam band reaches it; weights sum to 1; holes hand
over; the writer's threads change no byte."""

from __future__ import annotations

import filecmp
import functools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from scipy import ndimage
from scipy.ndimage import gaussian_filter
from stitch_fixtures import PARAMS, truth_for

from processing.stitched_maps import MAP_DTYPES, MAP_FILES, write_stitched_maps_streamed
from processing.stitching.blending import TRUNCATE, halo_px, low_band
from processing.stitching.executors import InlineExecutor
from processing.stitching.layout import make_layout
from processing.stitching.plan import StitchPlan, placements_for, plan_stitch, windows
from processing.stitching.seams import TileRect, band_geometry, band_weights, priority, reach_px
from processing.stitching.stitch import blend_band_px, stitch_in_memory
from processing.stitching.tasks import place_tile
from processing.stitching.tile_source import MemoryTileSource
from processing.stitching.window import blend_window_task
from processing.synthetic_tiles import TileDegradation, cut_tiles
from processing.tile_maps import TileMapsInfo


@dataclass
class _Spy:
    """A map that notes the tile-pixel rects read from it."""

    arr: Any
    rects: list[tuple[int, int, int, int]]

    def __getitem__(self, key: Any) -> Any:
        if isinstance(key, tuple) and len(key) == 2 and isinstance(key[0], slice):
            r, c = key
            self.rects.append((r.start or 0, r.stop, c.start or 0, c.stop))
        return self.arr[key]


@dataclass
class ReadLog:
    """A real in-memory tile source that also notes which tiles' maps were read, and where."""

    source: MemoryTileSource
    read: set[int] = field(default_factory=set)
    rects: dict[int, list[tuple[int, int, int, int]]] = field(default_factory=dict)

    def info(self, k: int) -> TileMapsInfo:
        return self.source.info(k)

    def array(self, k: int, name: str) -> Any:
        self.read.add(k)
        return _Spy(self.source.array(k, name), self.rects.setdefault(k, []))

    def has(self, k: int, name: str) -> bool:
        return self.source.has(k, name)


@functools.cache
def _plan_2x4(dropout: float) -> tuple[MemoryTileSource, StitchPlan, float]:
    # 75 % overlap along columns: many tiles reach each window
    truth = truth_for(1, 1, kind="astronaut", seed=8)
    scan = cut_tiles(
        truth,
        rows=2,
        cols=4,
        tile_px=(128, 192),
        overlap=(0.5, 0.75),
        degradation=TileDegradation(dropout_fraction=dropout),
        seed=9,
    )
    source = MemoryTileSource(tuple(scan.tiles))
    plan = plan_stitch(
        source,
        make_layout([t.info for t in scan.tiles], []),
        params=PARAMS,
        executor=InlineExecutor(),
    )
    return source, plan, blend_band_px(plan, PARAMS)


def _grown(
    w: tuple[int, int, int, int], m: int, shape: tuple[int, int]
) -> tuple[int, int, int, int]:
    return (max(w[0] - m, 0), min(w[1] + m, shape[0]), max(w[2] - m, 0), min(w[3] + m, shape[1]))


def test_a_tile_outside_every_band_of_a_window_is_not_read() -> None:
    source, plan, band = _plan_2x4(dropout=0.0)
    halo = halo_px(PARAMS.sigma_px)
    g, _ = band_geometry(band)
    reach = halo + reach_px(band)
    h, w_ = plan.canvas_shape
    skipped = 0
    for w in windows(plan.canvas_shape, 64):
        big = _grown(w, halo, plan.canvas_shape)
        # brute force, at full resolution: the owner of every pixel near the window
        near = _grown(big, int(band / 2) + 2 * g, plan.canvas_shape)
        rows, cols = np.arange(near[0], near[1]), np.arange(near[2], near[3])
        prio = np.stack(
            [priority(TileRect(p.origin_px, p.shape), rows, cols, band) for p in plan.placements]
        )
        owners = {plan.placements[int(k)].k for k in np.unique(np.argmax(prio, axis=0))}
        log = ReadLog(source)
        reaching = placements_for(plan, w, reach)
        blend_window_task(
            log,
            reaching,
            w,
            canvas_shape=plan.canvas_shape,
            sigma_px=PARAMS.sigma_px,
            band_px=band,
            blend_tiles=PARAMS.blend_tiles,
        )
        # a tile that owns nothing within half a band (+ 2 coarse steps) is never read,
        # except to hand over at the tiles' resampling rims (on the canvas border here)
        for k in log.read - owners:
            oy, ox = plan.placements[k].origin_px
            for r0, r1, c0, c1 in log.rects[k]:
                # the read rect on the canvas, less place_tile's 3-px margin of taps
                a0, a1, b0, b1 = r0 + oy + 3, r1 + oy - 3, c0 + ox + 3, c1 + ox - 3
                edge = min(a1, h - a0, b1, w_ - b0)  # farthest reach from the border
                assert a0 <= 4 or a1 >= h - 4 or b0 <= 4 or b1 >= w_ - 4, (w, k)
                assert edge <= 8 or min(a1 - a0, b1 - b0) <= 8, (w, k)
        skipped += len(placements_for(plan, w, halo)) - len(log.read)
    assert skipped > 0  # the layout does have tiles that reach a window without taking part


def test_band_weights_sum_to_one_and_vanish_outside_the_band() -> None:
    _, plan, band = _plan_2x4(dropout=0.0)
    h, w = plan.canvas_shape
    rects = [TileRect(p.origin_px, p.shape) for p in plan.placements]
    bw = band_weights(rects, (0, h, 0, w), band)
    region = (0, h, 0, w)
    weights = np.stack([bw.at(n, region).astype(np.float64) for n in range(len(bw.tiles))])
    total = weights.sum(axis=0)
    # every pixel half a band (+ 1 coarse step) from the canvas edge is covered all round
    g, eff = band_geometry(band)
    m = int(eff / 2) + g
    np.testing.assert_allclose(total[m:-m, m:-m], 1.0, rtol=0, atol=1e-6)
    assert ((total > 0) & (total <= 1 + 1e-6)).all()
    # a tile's weight is 1 deep in its own cell and 0 more than half a band outside it
    rows, cols = np.arange(h), np.arange(w)
    prio = np.stack([priority(r, rows, cols, eff) for r in rects])
    owner = np.argmax(prio, axis=0)
    for n, k in enumerate(bw.tiles):
        own = np.pad(owner == k, 1).astype(np.uint8)  # beyond the canvas: nobody's
        inside = ndimage.distance_transform_cdt(own, metric="chessboard")[1:-1, 1:-1]
        outside = ndimage.distance_transform_cdt(1 - own, metric="chessboard")[1:-1, 1:-1]
        assert (weights[n][inside > eff / 2 + g] > 1 - 1e-6).all()
        assert (weights[n][outside > eff / 2 + g] == 0).all()
        assert ((weights[n] > 0) & (weights[n] < 1 - 1e-6)).any()  # a ramp, not a step


def test_unmeasured_pixels_hand_over_to_a_valid_neighbour() -> None:
    source, plan, _ = _plan_2x4(dropout=0.02)
    canvas = stitch_in_memory(list(source.tiles), params=PARAMS, whole=False)[0]
    h, w = plan.canvas_shape
    any_ok = np.zeros((h, w), dtype=bool)
    for p in plan.placements:
        t = place_tile(source, p, (0, h, 0, w), with_masks=False)
        if t is not None:
            any_ok[t.region()] |= t.ok
    cov = canvas.arrays["coverage"].astype(bool)
    np.testing.assert_array_equal(cov, any_ok)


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
