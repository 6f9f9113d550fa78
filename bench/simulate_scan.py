"""Benchmark: `paintscan simulate` per tile, against rendering the same tile alone.

Runs a whole SIMULATED scan (calibration, every tile, truth, contact sheet) and
times each tile from the progress callback. The baseline, measured in the same
run, is ``render_tile`` for one tile of the same painting and rig with nothing
written; the ratio is the simulator's overhead (archive writing with fsync,
hashing, bookkeeping) on top of rendering.

    .venv/bin/python bench/simulate_scan.py [--preset eighth] [--tiles 2 2] [--workers 2]
"""

from __future__ import annotations

import argparse
import itertools
import tempfile
import time
from pathlib import Path

from processing.synthetic.paintings import FULL_PIXEL_MM, make_painting
from processing.synthetic.simulate_scan import SimulationRequest, painting_size, simulate_scan
from processing.virtual_rig.render import render_tile
from processing.virtual_rig.rig import Preset, perturbed_rig
from processing.virtual_rig.routine import PatternSet, tile_routine


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="eighth")
    ap.add_argument("--painting", default="sunflowers")
    ap.add_argument("--tiles", type=int, nargs=2, default=(2, 2))
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        req = SimulationRequest(
            out=Path(tmp) / "scan",
            preset=args.preset,
            painting=args.painting,
            tiles=tuple(args.tiles),
            workers=args.workers,
            charuco_poses=9,
        )
        stamps: list[tuple[str, float]] = []

        def on_progress(step: str, done: int, total: int) -> None:
            stamps.append((step, time.perf_counter()))

        t0 = time.perf_counter()
        summary = simulate_scan(req, progress=on_progress)
        t_total = time.perf_counter() - t0
        stamps.append(("end", time.perf_counter()))
        spans = {a[0]: b[1] - a[1] for a, b in itertools.pairwise(stamps)}
        tile_times = [v for k, v in spans.items() if " tile " in k]
        cal = sum(v for k, v in spans.items() if "calibration" in k)

        preset = Preset.named(args.preset)
        truth = make_painting(
            args.painting, size_mm=painting_size(req), pixel_mm=FULL_PIXEL_MM / preset.scale
        ).moved_to(20.0, 20.0)
        rig = perturbed_rig(preset, 0)
        routine = tile_routine(PatternSet.paper())
        cx, cy = truth.centre_mm
        t = time.perf_counter()
        for _ in render_tile(truth, rig, (cx, cy), routine, seed=1, workers=args.workers):
            pass
        t_render = time.perf_counter() - t

    scan = summary.scans[0]
    per_tile = sum(tile_times) / len(tile_times)
    print(
        f"preset {args.preset}, {scan.grid[0]} x {scan.grid[1]} tiles, {scan.frames} frames, "
        f"{scan.bytes / 1e6:.0f} MB, workers {args.workers}"
    )
    print(f"whole simulate {t_total:.1f} s (calibration {cal:.1f} s)")
    print(
        f"per tile: simulate {per_tile:.2f} s, render alone {t_render:.2f} s, "
        f"ratio {per_tile / t_render:.2f}"
    )


if __name__ == "__main__":
    main()
