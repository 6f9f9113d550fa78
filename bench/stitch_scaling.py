"""Benchmark: how stitch time and memory grow with tile count (4, 16, 64 SIMULATED tiles).

Square grids of tiles of 256 x 512 px (30 % overlap) cut from one synthetic
painting, stitched out-of-core on a Dask LocalCluster of 2 worker processes
(started once, outside the timings). Printed per grid: wall time, time per
tile, peak RSS of the process tree above its level before the run, and the
ratios against the 4-tile run (the baseline, measured in the same run). A
bounded-memory stitcher keeps the peak nearly flat while time grows about
linearly with the tile count.

    .venv/bin/python bench/stitch_scaling.py [--tile 256 512]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from stitch_common import PeakRss, synthetic_set, truth_for

from processing.stitching.executors import DaskExecutor, start_client
from processing.stitching.params import StitchParams
from processing.stitching.stitch import stitch_folder
from processing.synthetic_tiles import registration_rms_px


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tile", type=int, nargs=2, default=(256, 512), help="rows cols, px")
    ap.add_argument("--pixel-mm", type=float, default=0.2)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    tile = (int(args.tile[0]), int(args.tile[1]))
    truth = truth_for(8, 8, tile, 0.3, pixel_mm=args.pixel_mm)
    params = StitchParams(window_px=512)
    client = start_client(scheduler=None, workers=args.workers)
    rows_out = []
    try:
        for side in (2, 4, 8):
            with tempfile.TemporaryDirectory() as tmp:
                root = Path(tmp) / "tiles"
                scan = synthetic_set(root, truth, rows=side, cols=side, tile_px=tile, overlap=0.3)
                client.run(lambda: __import__("gc").collect())
                with PeakRss() as mem:
                    t0 = time.perf_counter()
                    report = stitch_folder(
                        root, Path(tmp) / "out", params=params, executor=DaskExecutor(client)
                    )
                    dt = time.perf_counter() - t0
                rms = registration_rms_px(
                    {t.tile_id: t.position_px for t in report.tiles}, scan.true_px
                )
                growth = (mem.peak_bytes - mem.baseline_bytes) / 2**20
                rows_out.append(
                    (side * side, dt, mem.cpu_s, mem.peak_gib, growth, rms, report.canvas_shape)
                )
    finally:
        client.close()
    base_t, base_m = rows_out[0][1], rows_out[0][4]
    print(
        f"{'tiles':>6}{'canvas px':>16}{'time s':>9}{'CPU s':>8}{'s/tile':>8}{'peak GiB':>10}"
        f"{'growth MiB':>12}{'RMS px':>8}{'time ratio':>12}{'mem ratio':>11}"
    )
    for n, dt, cpu, peak, growth, rms, shape in rows_out:
        print(
            f"{n:>6}{f'{shape[0]}x{shape[1]}':>16}{dt:>9.1f}{cpu:>8.1f}{dt / n:>8.2f}{peak:>10.2f}"
            f"{growth:>12.0f}{rms:>8.3f}{dt / base_t:>12.2f}{growth / max(base_m, 1):>11.2f}"
        )


if __name__ == "__main__":
    main()
