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

Full resolution is 25 um (tiles 7200 x 3600 px, a 16000 x 12000 px canvas).
At a coarser ``--pixel-mm`` the full-resolution time is estimated from the
measured phases: pair registration and harmonisation as measured (their
windows are capped: a 1024-px central crop per pair, decimated to 512 px,
and 16 windows of 64 px per overlap, the same as at full resolution from
0.05 mm down), tile planes, blending and writing x (pixel ratio). The set is
generated once into the temp folder (``stitch_common.cached_set``).

Printed: wall and CPU seconds (this process and its children, the Dask
workers), peak RSS of the process tree, load average, registration error
against the known positions, seam steps, per-phase times, and ratios
against the paper's 4 h and against the same stitch in one process
(baseline measured in this run).

    .venv/bin/python bench/stitch_sunflowers.py [--pixel-mm 0.1] [--skip-inline]
"""

from __future__ import annotations

import argparse
import gc
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from stitch_common import PeakRss, cached_set

from processing.stitching.executors import DaskExecutor, InlineExecutor, start_client
from processing.stitching.report import StitchReport
from processing.stitching.stitch import stitch_folder
from processing.synthetic_tiles import registration_rms_px

PAPER_S = 4 * 3600.0
FULL_PIXEL_MM = 0.025
ROWS, COLS = 6, 7
TILE_MM = (180.0, 90.0)  # rows (y) x cols (x) extent of one field, mm
PAINTING_MM = (400.0, 300.0)  # height x width


def _run(
    root: Path, out: Path, executor: Any
) -> tuple[StitchReport, float, PeakRss, list[tuple[str, float, float]]]:
    phases: list[tuple[str, float, float]] = []
    with PeakRss() as mem:
        t0 = time.perf_counter()
        report = stitch_folder(
            root,
            out,
            executor=executor,
            on_phase=lambda name, s: phases.append((name, s, mem.cpu_now())),
        )
        dt = time.perf_counter() - t0
    shutil.rmtree(out, ignore_errors=True)
    return report, dt, mem, phases


def _estimate(phases: list[tuple[str, float]], total: float, scale: float) -> float:
    """Full-resolution time: capped phases as measured, the rest x pixel ratio."""
    est, last = 0.0, 0.0
    for name, s in [*phases, ("end", total)]:
        dt = s - last
        last = s
        capped = name.startswith(("pair registration", "global solve", "harmonisation"))
        est += dt if capped else dt * scale
    return est


def _wall(phases: list[tuple[str, float, float]]) -> list[tuple[str, float]]:
    return [(n, s) for n, s, _ in phases]


def _cpu(phases: list[tuple[str, float, float]]) -> list[tuple[str, float]]:
    return [(n, c) for n, _, c in phases]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pixel-mm", type=float, default=0.1)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--skip-inline", action="store_true", help="skip the 1-process baseline")
    ap.add_argument(
        "--threads", action="store_true", help="1 worker process with --workers threads"
    )
    args = ap.parse_args()
    px = args.pixel_mm
    tile = (round(TILE_MM[0] / px), round(TILE_MM[1] / px))
    overlap = (
        1 - (PAINTING_MM[0] - TILE_MM[0]) / (ROWS - 1) / TILE_MM[0],
        1 - (PAINTING_MM[1] - TILE_MM[1]) / (COLS - 1) / TILE_MM[1],
    )
    scale = (px / FULL_PIXEL_MM) ** 2
    t0 = time.perf_counter()
    root, true_px = cached_set(ROWS, COLS, tile, overlap, pixel_mm=px)
    print(
        f"{len(true_px)} SIMULATED tiles of {tile[0]} x {tile[1]} px at {px} mm, overlap "
        f"{overlap[0]:.0%} (rows) / {overlap[1]:.0%} (cols), in {root} "
        f"(ready in {time.perf_counter() - t0:.0f} s)"
    )
    gc.collect()
    load0 = os.getloadavg()[0]
    client = start_client(scheduler=None, workers=args.workers, threads=args.threads)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            report, t_dask, mem, phases = _run(root, Path(tmp) / "out", DaskExecutor(client))
    finally:
        client.close()
    load1 = os.getloadavg()[0]
    base = None
    if not args.skip_inline:
        with tempfile.TemporaryDirectory() as tmp:
            base = _run(root, Path(tmp) / "out", InlineExecutor())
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
        f"load average (1 min) before / after: {load0:.1f} / {load1:.1f} on {os.cpu_count()} CPUs"
    )
    kind = "threads" if args.threads else "processes"
    print(
        f"stitch with {args.workers} Dask {kind}: wall {t_dask:.1f} s, CPU {mem.cpu_s:.1f} s "
        f"(all processes), peak RSS {mem.peak_gib:.2f} GiB"
    )
    last_s, last_c = 0.0, 0.0
    for name, s, c in phases:
        print(f"  {s:7.1f} s  {name}  (phase: {s - last_s:.1f} s wall, {c - last_c:.1f} s CPU)")
        last_s, last_c = s, c
    est = _estimate(_wall(phases), t_dask, scale)
    est_cpu = _estimate(_cpu(phases), mem.cpu_s, scale)
    print(
        f"full-resolution estimate (x{scale:.0f} pixels, capped phases as measured): "
        f"{est / 60:.1f} min wall (target <= 10 min); paper 240 min; "
        f"ratio estimate / paper: {est / PAPER_S:.3f}"
    )
    print(
        f"same estimate from CPU seconds: {est_cpu / 60:.1f} CPU-min, i.e. "
        f"{est_cpu / 120:.1f} min wall on 2 fully available cores "
        f"(this run got {mem.cpu_s / t_dask:.2f} cores on average)"
    )
    if base is not None:
        _, t1, mem1, phases1 = base
        est1 = _estimate(_wall(phases1), t1, scale)
        print(
            f"stitch in 1 process (baseline): wall {t1:.1f} s, CPU {mem1.cpu_s:.1f} s, "
            f"peak RSS {mem1.peak_gib:.2f} GiB; full-resolution estimate {est1 / 60:.1f} min"
        )
        print(f"ratio wall {args.workers} workers / 1 process: {t_dask / t1:.2f}")


if __name__ == "__main__":
    main()
