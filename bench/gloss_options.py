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
import sys
import time
from pathlib import Path
from typing import Any

from reconstruct_tile import _render, cached_tile, gloss_figures  # bench/ is on sys.path

from processing.reconstruct.evaluation import pearson, specular_peak_truth
from processing.reconstruct.tile_pipeline import ProcessOptions

DEFAULT_CACHE = Path("/tmp/paintscan-bench-reconstruct/sixteenth_sunflowers_metered")


def score(cache: Path, options: dict[str, Any]) -> dict[str, float]:
    """Reconstruct the cached tile with ``options`` and score its gloss against the truth."""
    tile = cached_tile(cache)
    t, cpu = time.perf_counter(), time.process_time()
    p = tile.reconstruct(ProcessOptions(**options))
    wall, cpu = time.perf_counter() - t, time.process_time() - cpu
    peak = specular_peak_truth(tile.scene["truth"], tile.scene["rig"], p.height.grid)
    return {
        **gloss_figures(p, tile.scene),
        "r_infilled": pearson(p.gloss, peak, p.height.valid),
        "mask_normal": float(p.mask_normal.mean()),
        "mask_shadow": float(p.mask_shadow.mean()),
        "wall_s": wall,
        "cpu_s": cpu,
    }


def _line(tag: str, s: dict[str, float]) -> str:
    return (
        f"{tag}: r {s['pearson_r']:.4f} (vs rho_s {s['pearson_r_ggx']:.4f}) on "
        f"{s['gloss_used']:.1%} of the tile; "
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
        f"variant / baseline: r {var['pearson_r'] / base['pearson_r']:.4f}, share "
        f"{var['gloss_used'] / base['gloss_used']:.3f}, CPU {var['cpu_s'] / base['cpu_s']:.3f}; "
        f"load {os.getloadavg()[0]:.1f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
