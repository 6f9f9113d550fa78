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


def _progress(label: str, seconds: float) -> None:
    print(f"     .. {label}: {seconds:.2f} s", flush=True)


def render_once(truth: PaintingTruth, preset: Preset, workers: int) -> dict[str, float]:
    """Render the paper's routine for one tile; seconds per stage."""
    rig = perturbed_rig(preset, seed=1)
    routine = tile_routine(PatternSet.paper())
    times: dict[str, float] = {}
    cpu0 = time.process_time()
    t0 = time.perf_counter()
    scene = prepare_scene(truth, rig, (0.0, 0.0))
    t_scene = time.perf_counter() - t0
    times["crop + shadows"] = t_scene
    _progress(f"workers={workers} crop + shadows", t_scene)
    total_frames = 0.0
    checksum = 0
    for cam in ("left", "right", "gloss"):
        t0 = time.perf_counter()
        buf = (
            gloss_buffers(scene, workers) if cam == "gloss" else stereo_buffers(scene, cam, workers)
        )
        times[f"geometry {cam}"] = time.perf_counter() - t0
        _progress(f"workers={workers} geometry {cam}", times[f"geometry {cam}"])
        for spec in (f for f in routine if f.camera == cam):
            t0 = time.perf_counter()
            frame = render_frame(spec, scene.rig, buf, seed=3, workers=workers)
            total_frames += time.perf_counter() - t0
            checksum ^= int(frame.sum())
        del buf  # free this camera's buffers before the next camera's
    times["28 frames"] = total_frames
    _progress(f"workers={workers} 28 frames", total_frames)
    times["total"] = sum(times.values())
    times["cpu (all threads)"] = time.process_time() - cpu0
    return times


def run(preset: Preset, painting: str) -> None:
    """Bench one preset: 1 core vs all cores."""
    pixel = 0.025 / preset.scale if preset.scale < 1 else 0.025
    t0 = time.perf_counter()
    truth = make_painting(painting, size_mm=(330.0, 170.0), pixel_mm=pixel, seed=5)  # type: ignore[arg-type]
    truth = truth.moved_to(-130.0, -85.0)
    t_paint = time.perf_counter() - t0
    print(f"\n== preset {preset.name}: cameras {preset.sensor_px()}, painting {truth.shape} px")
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
    load = os.getloadavg()[0]
    print(f"   load average after: {load:.2f} (other jobs on this machine skew both runs)")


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
