"""Stitch a tile-maps set: in memory (small cases) or out-of-core onto a zarr canvas.

Both paths run the same plan (registration, solve, harmonisation) and the same
window blending; the out-of-core one writes each window into a chunked zarr
canvas on disk and then streams the canvas into the stitched layout.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import NamedTuple

from threadpoolctl import threadpool_limits

from processing.stitched_maps import write_stitched_maps_streamed
from processing.stitching.blending import halo_px
from processing.stitching.canvas import (
    MemoryCanvas,
    create_canvas,
    open_canvas,
    write_window_task,
)
from processing.stitching.errors import LayoutError
from processing.stitching.executors import Executor, InlineExecutor
from processing.stitching.layout import TileLayout, make_layout
from processing.stitching.params import StitchParams
from processing.stitching.plan import StitchPlan, placements_for, plan_stitch, windows
from processing.stitching.report import StitchReport
from processing.stitching.seams import reach_px, seam_band_px
from processing.stitching.tasks import INFILLED, MASKS
from processing.stitching.tile_source import FolderTileSource, MemoryTileSource, TileSource
from processing.stitching.window import blend_window_task
from processing.tile_maps import (
    TileMaps,
    present_tiles,
    read_tile_maps_set_info,
)

CANVAS_DIR = ".canvas.zarr"
REPORT_FILE = "stitch_report.json"


def open_tile_set(root: Path) -> tuple[FolderTileSource, TileLayout, str]:
    """Source, layout and painting name of the tile-maps set at ``root``."""
    info = read_tile_maps_set_info(root)
    present, missing = present_tiles(root, info)
    source = FolderTileSource.open(root, present)
    for t, tid in zip(source.infos, present, strict=True):
        if t.tile_id != tid:
            raise LayoutError(f"{root / tid / 'tile.json'}: tile_id {t.tile_id!r}, folder {tid!r}")
    return source, make_layout(list(source.infos), missing), info.painting


def stitch_in_memory(
    tiles: list[TileMaps],
    *,
    missing: list[str] | None = None,
    params: StitchParams | None = None,
    executor: Executor | None = None,
    whole: bool = True,
) -> tuple[MemoryCanvas, StitchPlan]:
    """Stitch tiles held in memory into in-memory maps.

    Parameters
    ----------
    tiles
        The present tiles.
    missing
        Ids of planned tiles that have no maps (reported, left as holes).
    whole
        Blend the whole canvas as one window (True) or window by window.
    """
    with threadpool_limits(limits=1, user_api="blas"):
        return _stitch_in_memory(tiles, missing, params or StitchParams(), executor, whole)


def _stitch_in_memory(
    tiles: list[TileMaps],
    missing: list[str] | None,
    params: StitchParams,
    executor: Executor | None,
    whole: bool,
) -> tuple[MemoryCanvas, StitchPlan]:
    ex = executor or InlineExecutor()
    source = MemoryTileSource(tuple(tiles))
    layout = make_layout([t.info for t in tiles], list(missing or []))
    plan = plan_stitch(source, layout, params=params, executor=ex)
    blend = blend_setup(source, plan, params)
    canvas = MemoryCanvas.empty(plan.canvas_shape, infilled=INFILLED in blend.masks)
    size = max(plan.canvas_shape) if whole else params.window_px
    for w in windows(plan.canvas_shape, size):
        canvas.put(
            blend_window_task(
                source,
                placements_for(plan, w, blend.reach_px),
                w,
                canvas_shape=plan.canvas_shape,
                sigma_px=params.sigma_px,
                band_px=blend.band_px,
                blend_tiles=params.blend_tiles,
                mask_names=blend.masks,
            )
        )
    cov = canvas.arrays["coverage"]
    report = _with_coverage(plan.report, float(cov.mean()))
    return canvas, replace(plan, report=report)


def carried_masks(source: TileSource, n: int) -> tuple[str, ...]:
    """The tile masks the stitch carries: normal and shadow, and ``mask_infilled``
    when every tile has it (a set written before it, or mixed, stitches without it)."""
    if n and all(source.has(k, INFILLED) for k in range(n)):
        return (*MASKS, INFILLED)
    return MASKS


def blend_band_px(plan: StitchPlan, params: StitchParams) -> float:
    """The seam band of this stitch, px (``seams.seam_band_px``)."""
    return seam_band_px(
        params.blend_band_mm,
        pixel_mm=plan.pixel_mm,
        halo_px=halo_px(params.sigma_px),
        overlap_px=plan.ramp_px,
    )


class BlendSetup(NamedTuple):
    """What every window of one stitch is blended with."""

    masks: tuple[str, ...]  # the tile masks carried (``carried_masks``)
    band_px: float  # seam band on the stitched grid (``blend_band_px``)
    reach_px: int  # how far beyond a window a tile still matters: low-band halo + seam reach


def blend_setup(source: TileSource, plan: StitchPlan, params: StitchParams) -> BlendSetup:
    """The carried masks, the seam band and the reach of the stitch ``plan`` of ``source``."""
    band = blend_band_px(plan, params)
    return BlendSetup(
        masks=carried_masks(source, len(plan.placements)),
        band_px=band,
        reach_px=halo_px(params.sigma_px) + reach_px(band),
    )


def _with_coverage(report: StitchReport, fraction: float) -> StitchReport:
    return replace(report, coverage_fraction=fraction)


def assemble_on_disk(
    source: TileSource, plan: StitchPlan, *, params: StitchParams, executor: Executor, store: Path
) -> float:
    """Blend every window into a zarr canvas at ``store``; returns the covered fraction."""
    blend = blend_setup(source, plan, params)
    create_canvas(
        store, plan.canvas_shape, chunk=params.window_px, infilled=INFILLED in blend.masks
    )
    calls = [
        dict(
            source=source,
            placements=placements_for(plan, w, blend.reach_px),
            window=w,
            canvas_shape=plan.canvas_shape,
            sigma_px=params.sigma_px,
            band_px=blend.band_px,
            store=store,
            blend_tiles=params.blend_tiles,
            mask_names=blend.masks,
        )
        for w in windows(plan.canvas_shape, params.window_px)
    ]
    covered = sum(executor.map(write_window_task, calls))
    return covered / float(plan.canvas_shape[0] * plan.canvas_shape[1])


def stitch_folder(
    root: Path,
    out: Path,
    *,
    params: StitchParams | None = None,
    executor: Executor | None = None,
    exr_height: bool = True,
    keep_canvas: bool = False,
    on_phase: Callable[[str, float], None] | None = None,
) -> StitchReport:
    """Stitch the tile-maps set at ``root`` out-of-core into the stitched folder ``out``.

    Memory per task is one output window and the tiles that reach it, whatever
    the painting's size. Writes ``maps.json``, the pyramidal TIFFs,
    ``height_um.exr`` and ``stitch_report.json``. ``on_phase(name, seconds)`` is
    called as each phase ends (for progress display).
    """
    with threadpool_limits(limits=1, user_api="blas"):
        return _stitch_folder(
            root,
            out,
            params or StitchParams(),
            executor,
            exr_height=exr_height,
            keep=keep_canvas,
            on_phase=on_phase,
        )


def _stitch_folder(
    root: Path,
    out: Path,
    params: StitchParams,
    executor: Executor | None,
    *,
    exr_height: bool,
    keep: bool,
    on_phase: Callable[[str, float], None] | None,
) -> StitchReport:
    ex = executor or InlineExecutor()
    t0 = time.perf_counter()

    def phase(name: str) -> None:
        if on_phase is not None:
            on_phase(name, time.perf_counter() - t0)

    source, layout, painting = open_tile_set(root)
    plan = plan_stitch(source, layout, params=params, executor=ex, on_phase=phase)
    out.mkdir(parents=True, exist_ok=True)
    store = out / CANVAS_DIR
    fraction = assemble_on_disk(source, plan, params=params, executor=ex, store=store)
    phase("blended onto the canvas")
    report = _with_coverage(plan.report, fraction)
    summary = {
        "stitch": {
            "canvas_origin_mm": list(plan.canvas_origin_mm),
            "tiles": len(report.tiles),
            "missing_tiles": report.missing_tiles,
            "dropped_pairs": [[p.tile_i, p.tile_j, p.status] for p in report.dropped],
            "coverage_fraction": fraction,
            "report": REPORT_FILE,
        }
    }
    write_stitched_maps_streamed(
        out,
        painting=painting,
        pixel_mm=plan.pixel_mm,
        arrays=open_canvas(store),
        extra=summary,
        exr_height=exr_height,
    )
    (out / REPORT_FILE).write_text(json.dumps(report.to_json(), indent=2) + "\n", encoding="utf-8")
    if not keep:
        shutil.rmtree(store, ignore_errors=True)
    phase("written")
    return report
