"""Benchmark: a Sunflowers-size scan (30 x 40 cm, 42 tiles of 180 x 90 mm) stitched end to end.

SIMULATED tiles are cut from a synthetic Sunflowers-like painting and written
as a tile-maps set; ``stitch_folder`` then runs out-of-core on a Dask
LocalCluster (2 worker processes): registration, solve, harmonisation,
blending onto a zarr canvas, pyramidal BigTIFF (+ EXR) output. Printed: wall
time, peak RSS of the whole process tree, registration error against the
known positions, seam steps, and ratios against the paper's 4 h and against
the same stitch run in one process (baseline measured in this run).

The paper's tile count and tile size only cover 30 x 40 cm with more than its
quoted 30 % overlap: 7 columns x 6 rows of 90 mm x 180 mm fields overlap by
61 % and 76 %. Kept as is: it is the heavier case for a stitcher.

Full resolution is 25 um; ``--pixel-mm 0.1`` (the default) has 1/16 of the
pixels, and the full-resolution time is estimated by scaling the measured time
by the pixel ratio (registration windows are capped at 1024 px, so this
over-estimates registration; blending and I/O do scale with pixels).

    .venv/bin/python bench/stitch_sunflowers.py [--pixel-mm 0.1] [--skip-inline]
"""

from __future__ import annotations

import argparse
import gc
import tempfile
import time
from pathlib import Path

import numpy as np
from stitch_common import PeakRss, synthetic_set, truth_for

from processing.stitching.executors import DaskExecutor, InlineExecutor, start_client
from processing.stitching.stitch import stitch_folder
from processing.synthetic_tiles import registration_rms_px

PAPER_S = 4 * 3600.0
FULL_PIXEL_MM = 0.025
ROWS, COLS = 6, 7
TILE_MM = (180.0, 90.0)  # rows (y) x cols (x) extent of one field, mm
PAINTING_MM = (400.0, 300.0)  # height x width


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pixel-mm", type=float, default=0.1)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--skip-inline", action="store_true", help="skip the 1-process baseline")
    args = ap.parse_args()
    px = args.pixel_mm
    tile = (round(TILE_MM[0] / px), round(TILE_MM[1] / px))
    overlap = (
        1 - (PAINTING_MM[0] - TILE_MM[0]) / (ROWS - 1) / TILE_MM[0],
        1 - (PAINTING_MM[1] - TILE_MM[1]) / (COLS - 1) / TILE_MM[1],
    )
    scale = (px / FULL_PIXEL_MM) ** 2
    t0 = time.perf_counter()
    truth = truth_for(ROWS, COLS, tile, overlap, pixel_mm=px)
    print(f"truth {truth.shape[0]} x {truth.shape[1]} px in {time.perf_counter() - t0:.0f} s")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "tiles"
        t0 = time.perf_counter()
        scan = synthetic_set(root, truth, rows=ROWS, cols=COLS, tile_px=tile, overlap=overlap)
        print(
            f"{len(scan.tiles)} SIMULATED tiles of {tile[0]} x {tile[1]} px at {px} mm, overlap "
            f"{overlap[0]:.0%} (rows) / {overlap[1]:.0%} (cols), written in "
            f"{time.perf_counter() - t0:.0f} s"
        )
        true_px = scan.true_px
        del scan, truth  # the bench's own copies are not the stitcher's memory
        gc.collect()
        phases: list[tuple[str, float]] = []
        client = start_client(scheduler=None, workers=args.workers)
        try:
            with PeakRss() as mem:
                t0 = time.perf_counter()
                report = stitch_folder(
                    root,
                    Path(tmp) / "out",
                    executor=DaskExecutor(client),
                    on_phase=lambda name, s: phases.append((name, s)),
                )
                t_dask = time.perf_counter() - t0
        finally:
            client.close()
        t_inline = None
        if not args.skip_inline:
            with PeakRss() as mem1:
                t0 = time.perf_counter()
                stitch_folder(root, Path(tmp) / "out1", executor=InlineExecutor())
                t_inline = time.perf_counter() - t0
    solved = {t.tile_id: t.position_px for t in report.tiles}
    rms = registration_rms_px(solved, true_px)
    steps = [p.seam_step_um for p in report.pairs if p.seam_step_um is not None]
    h, w = report.canvas_shape
    print(f"canvas {h} x {w} px ({h * w / 1e6:.1f} Mpx per map)")
    print(
        f"registration error {rms:.3f} px RMS; pairs {len(report.pairs)}, "
        f"dropped {len(report.dropped)}"
    )
    print(
        f"seam height step (RMS over overlap): median {np.median(steps):.2f} um, "
        f"max {np.max(steps):.2f} um"
    )
    print(
        f"stitch with {args.workers} Dask workers: {t_dask:.1f} s, peak RSS {mem.peak_gib:.2f} GiB"
    )
    if t_inline is not None:
        print(f"stitch in 1 process (baseline): {t_inline:.1f} s, peak RSS {mem1.peak_gib:.2f} GiB")
        print(f"ratio time {args.workers} workers / 1 process: {t_dask / t_inline:.2f}")
    for name, s in phases:
        print(f"  {s:7.1f} s  {name}")
    t_plan = phases[0][1]
    est = t_plan + (t_dask - t_plan) * scale
    print(
        "full-resolution estimate: registration as measured (its windows are capped at 1024 px)"
        f" + blending and writing x{scale:.0f} (pixels): {est / 60:.1f} min (target <= 10 min);"
        f" paper 240 min; ratio estimate / paper: {est / PAPER_S:.3f}"
    )


if __name__ == "__main__":
    main()
