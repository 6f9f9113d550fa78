"""Benchmark: render one tile of the paper's 28-frame routine, on one core and on two.

Runs a reduced tile (1/8 preset) and, unless ``--reduced-only``, a full-resolution
tile (three 7424 × 4924 cameras). Each is rendered twice: pinned to one CPU
with ``workers=1`` (the baseline), then on every CPU with ``workers=2``.
Prints the times per stage and the 2-core/1-core ratio, measured in this run.

    .venv/bin/python bench/render_tile.py [--reduced-only] [--painting sunflowers]

Everything rendered is simulated.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable

import numpy as np

from processing.synthetic.paintings import make_painting
from processing.virtual_rig import (
    PaintingTruth,
    PatternSet,
    Preset,
    gloss_buffers,
    perturbed_rig,
    prepare_scene,
    render_frame,
    stereo_buffers,
    tile_routine,
)


def _timed(fn: Callable[[], object]) -> tuple[float, object]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def render_once(truth: PaintingTruth, preset: Preset, workers: int) -> dict[str, float]:
    """Render the paper's routine for one tile; seconds per stage."""
    rig = perturbed_rig(preset, seed=1)
    routine = tile_routine(PatternSet.paper())
    times: dict[str, float] = {}
    t_scene, scene = _timed(lambda: prepare_scene(truth, rig, (0.0, 0.0)))
    times["crop + shadows"] = t_scene
    total_frames = 0.0
    checksum = 0
    for cam in ("left", "right", "gloss"):
        t_geo, buf = _timed(
            lambda c=cam: gloss_buffers(scene, workers)  # type: ignore[misc]
            if c == "gloss"
            else stereo_buffers(scene, c, workers)
        )
        times[f"geometry {cam}"] = t_geo
        for spec in (f for f in routine if f.camera == cam):
            t_f, frame = _timed(
                lambda s=spec: render_frame(s, scene.rig, buf, seed=3, workers=workers)  # type: ignore[misc]
            )
            total_frames += t_f
            checksum ^= int(np.asarray(frame).sum())
        del buf
    times["28 frames"] = total_frames
    times["total"] = sum(times.values())
    return times


def run(preset: Preset, painting: str) -> None:
    """Bench one preset: 1 core vs all cores."""
    pixel = 0.025 / preset.scale if preset.scale < 1 else 0.025
    t_paint, truth = _timed(
        lambda: make_painting(painting, size_mm=(330.0, 170.0), pixel_mm=pixel, seed=5).moved_to(-130.0, -85.0)  # type: ignore[arg-type]
    )
    assert isinstance(truth, PaintingTruth)
    print(f"\n== preset {preset.name}: cameras {preset.sensor_px()}, painting {truth.shape} px at {pixel} mm")
    print(f"   (painting generated in {t_paint:.1f} s, not counted)")
    cpus = sorted(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpus[0]})
    try:
        one = render_once(truth, preset, workers=1)
    finally:
        os.sched_setaffinity(0, set(cpus))
    two = render_once(truth, preset, workers=2)
    print(f"   {'stage':<18}{'1 core (s)':>12}{'2 cores (s)':>13}{'ratio 2c/1c':>13}")
    for k in one:
        print(f"   {k:<18}{one[k]:>12.2f}{two[k]:>13.2f}{two[k] / max(one[k], 1e-9):>13.2f}")
    print(f"   speed-up on {len(cpus)} cores: {one['total'] / two['total']:.2f}x")


def main() -> None:
    """Entry point."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--reduced-only", action="store_true", help="skip the full-resolution tile")
    ap.add_argument("--painting", default="sunflowers")
    args = ap.parse_args()
    print("paintscan virtual rig render benchmark (SIMULATED frames)")
    print(f"load average before start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    run(Preset.eighth(), args.painting)
    if not args.reduced_only:
        run(Preset.full(), args.painting)


if __name__ == "__main__":
    main()
