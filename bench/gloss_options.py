"""Benchmark: gloss Pearson r of one cached tile under two reconstruction settings, same run.

Reconstructs one SIMULATED tile from a frame cache written by
``bench/reconstruct_tile.py`` (a folder under ``/tmp/paintscan-bench-reconstruct``)
twice, with the default ``ProcessOptions`` (the baseline) and with ``--options``
(a JSON object of ProcessOptions keys), and prints for each the figures the
gloss section of docs/reconstruction.md quotes:

- r: Pearson r of the corrected gloss before infill against the true specular
  peak (``evaluation.specular_peak_truth``) on the unmasked, measured pixels
  (outside the normal and shadow masks, valid height, finite gloss), and
  against ρ_s alone; the share of the tile scored;
- r of the infilled map on every valid pixel; the normal and shadow masks;
- wall and CPU seconds of ``reconstruct_tile``;

then the variant's r and time as ratios of the baseline's.

    .venv/bin/python bench/gloss_options.py [CACHE] --options '{"gloss_denoise_mm": null}'

With no CACHE (as ``bench/run_all.py`` runs it) the metered 1/16 Sunflowers cache is
used, rendered first if missing, and the variant is the gloss denoise turned off.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from processing.reconstruct.evaluation import pearson, specular_peak_truth, truth_on_grid
from processing.reconstruct.geometry import TileGeometry
from processing.reconstruct.height import FringeSet, SensorParams, fringe_set_from_names
from processing.reconstruct.tile_pipeline import ProcessOptions, TileCalibration, reconstruct_tile

DEFAULT_CACHE = Path("/tmp/paintscan-bench-reconstruct/sixteenth_sunflowers_metered")


def score(cache: Path, options: dict[str, Any]) -> dict[str, float]:
    """Reconstruct the cached tile with ``options`` and score its gloss against the truth."""
    with open(cache / "scene.pkl", "rb") as f:
        scene = pickle.load(f)
    rig, truth = scene["rig"], scene["truth"]
    sensor = SensorParams(
        black_level_dn=rig.sensor.black_level_dn,
        saturation_dn=rig.sensor.max_dn,
        gain_e_per_dn=rig.sensor.gain_e_per_dn,
        read_noise_e=rig.sensor.read_noise_e,
    )
    cal = TileCalibration(TileGeometry.from_rig(rig), sensor, None, "as-built rig")
    meter = cache / "metering.json"
    if meter.is_file():
        exposures = json.loads(meter.read_text())["exposures_s"]
        fringes = fringe_set_from_names(list(exposures), (16.0,), (6,), exposures)
    else:
        fringes = FringeSet((16.0,), (6,))
    angles = (0.0, 45.0, 90.0) if (cache / "gloss_pol45.npy").is_file() else (0.0, 90.0)
    t, cpu = time.perf_counter(), time.process_time()
    p = reconstruct_tile(
        lambda n: np.load(cache / f"{n}.npy", mmap_mode="r"),
        tile_id="r00_c00",
        fringes=fringes,
        polarizer_angles=angles,
        stage_mm=(0.0, 0.0),
        calibration=cal,
        options=ProcessOptions(**options),
    )
    wall, cpu = time.perf_counter() - t, time.process_time() - cpu
    h = p.height
    peak = specular_peak_truth(truth, rig, h.grid)
    rho = truth_on_grid(truth, h.grid, "specular", footprint_mm=rig.cam_gloss.footprint_mm())
    use = ~(p.mask_normal | p.mask_shadow) & h.valid & np.isfinite(p.gloss_uninfilled)
    return {
        "r": pearson(p.gloss_uninfilled, peak, use),
        "r_rho": pearson(p.gloss_uninfilled, rho, use),
        "share": float(use.mean()),
        "r_infilled": pearson(p.gloss, peak, h.valid),
        "mask_normal": float(p.mask_normal.mean()),
        "mask_shadow": float(p.mask_shadow.mean()),
        "wall_s": wall,
        "cpu_s": cpu,
    }


def _line(tag: str, s: dict[str, float]) -> str:
    return (
        f"{tag}: r {s['r']:.4f} (vs rho_s {s['r_rho']:.4f}) on {s['share']:.1%} of the tile; "
        f"infilled map on every valid pixel {s['r_infilled']:.4f}; normal mask "
        f"{s['mask_normal']:.1%}, shadow {s['mask_shadow']:.2%}; "
        f"{s['wall_s']:.1f} s wall, {s['cpu_s']:.1f} CPU s"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "cache", type=Path, nargs="?", help="a frame cache of bench/reconstruct_tile.py"
    )
    ap.add_argument(
        "--options", default='{"gloss_denoise_mm": null}', help="JSON object of ProcessOptions keys"
    )
    a = ap.parse_args()
    if a.cache is None:
        from reconstruct_tile import _render  # bench/ is on sys.path when run as a script

        a.cache = DEFAULT_CACHE
        _render(a.cache, "sixteenth", "sunflowers", True, True)
    if not (a.cache / "scene.pkl").is_file():
        print(f"gloss_options: {a.cache} is not a bench/reconstruct_tile.py cache", file=sys.stderr)
        return 2
    try:
        variant = json.loads(a.options)
        ProcessOptions(**variant)
    except (ValueError, TypeError) as exc:
        print(f"gloss_options: --options: {exc}", file=sys.stderr)
        return 2
    print(f"{a.cache.name}, load {os.getloadavg()[0]:.1f}", flush=True)
    base = score(a.cache, {})
    print(_line("baseline (default options)", base), flush=True)
    var = score(a.cache, variant)
    print(_line(f"variant {a.options}", var))
    print(
        f"variant / baseline: r {var['r'] / base['r']:.4f}, share "
        f"{var['share'] / base['share']:.3f}, CPU {var['cpu_s'] / base['cpu_s']:.3f}; "
        f"load {os.getloadavg()[0]:.1f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
