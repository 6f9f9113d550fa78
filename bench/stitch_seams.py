"""Benchmark: how visible the seams of the stitched maps are (SIMULATED 3 x 3 scan).

Tiles (256 x 384 px at 0.1 mm, 30 % overlap) are cut from a synthetic
Sunflowers-like painting with sub-pixel stage errors, per-tile gains, height
offsets and tilts and noise, and stitched in memory. Across every seam (the
middle of each neighbour pair's overlap, where the partition puts it) the
stitched map's error against the truth is compared in 32-px blocks 4-12 px
either side: the height-error jump (µm) and the luminance-ratio jump (%).
The baseline, measured in the same run, is the same jump across control lines
inside the tiles (a quarter of the way in from the seam, no seam there):
visibility = seam jump / control jump (about 1: the seam cannot be told from
the tile's own texture and noise).

    .venv/bin/python bench/stitch_seams.py [--band-mm 2.0]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from processing.stitching.params import StitchParams
from processing.stitching.stitch import stitch_in_memory
from processing.synthetic.paintings import make_painting
from processing.synthetic_tiles import _cut, cut_tiles, painting_shape_for

PIXEL_MM, TILE_PX, OVERLAP, MARGIN = 0.1, (256, 384), 0.3, 11


def _jumps(err: np.ndarray, line: int, lo: int, hi: int, *, vertical: bool) -> list[float]:
    out = []
    for s in range(lo, hi - 32, 32):
        if vertical:  # a vertical line at column `line`
            a = np.nanmedian(err[s : s + 32, line - 12 : line - 4])
            b = np.nanmedian(err[s : s + 32, line + 4 : line + 12])
        else:
            a = np.nanmedian(err[line - 12 : line - 4, s : s + 32])
            b = np.nanmedian(err[line + 4 : line + 12, s : s + 32])
        out.append(abs(float(b - a)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--band-mm", type=float, default=StitchParams().blend_band_mm)
    args = ap.parse_args()
    h, w = painting_shape_for(3, 3, TILE_PX, OVERLAP, MARGIN)
    truth = make_painting(
        "sunflowers", size_mm=(w * PIXEL_MM, h * PIXEL_MM), pixel_mm=PIXEL_MM, seed=3
    )
    scan = cut_tiles(truth, rows=3, cols=3, tile_px=TILE_PX, overlap=OVERLAP, seed=1)
    params = StitchParams(max_shift_mm=0.8, blend_band_mm=args.band_mm)
    t0 = time.perf_counter()
    canvas, plan = stitch_in_memory(scan.tiles, params=params)
    dt = time.perf_counter() - t0
    pos = {t.tile_id: t.position_px for t in plan.report.tiles}
    d = np.array([np.subtract(scan.true_px[t], pos[t]) for t in pos])
    off = (float(d[:, 0].mean()), float(d[:, 1].mean()))
    shape = plan.canvas_shape
    e_h = canvas.arrays["height_um"].astype(np.float64) - _cut(truth.height_um, off, shape)
    lum = canvas.arrays["color_linear"].astype(np.float64).mean(axis=2) / 65535
    lum_t = _cut(truth.albedo.mean(axis=2), off, shape)
    ratio = lum / np.maximum(lum_t, 1e-3)
    e_l = 100 * ratio / np.nanmedian(ratio)  # percent of the common gain
    th, tw = TILE_PX
    seams: dict[str, list[float]] = {"h": [], "l": []}
    ctrl: dict[str, list[float]] = {"h": [], "l": []}
    for p in plan.report.pairs:
        if p.status != "kept":
            continue
        (ri, ci), (rj, cj) = pos[p.tile_i], pos[p.tile_j]
        if abs(cj - ci) < 50 and rj > ri:  # vertical neighbours: a horizontal seam
            seam, q = round((ri + rj + th) / 2), round((rj + th - ri) / 4)
            lo, hi = round(max(ci, cj)) + 8, round(min(ci, cj) + tw) - 8
            vertical = False
        elif abs(rj - ri) < 50 and cj > ci:  # horizontal neighbours: a vertical seam
            seam, q = round((ci + cj + tw) / 2), round((cj + tw - ci) / 4)
            lo, hi = round(max(ri, rj)) + 8, round(min(ri, rj) + th) - 8
            vertical = True
        else:
            continue
        for key, err in (("h", e_h), ("l", e_l)):
            seams[key] += _jumps(err, seam, lo, hi, vertical=vertical)
            for c in (seam - q, seam + q):  # inside each tile, no seam
                ctrl[key] += _jumps(err, c, lo, hi, vertical=vertical)
    print(
        f"3 x 3 SIMULATED tiles, blend_band_mm {args.band_mm}, stitched in {dt:.1f} s; "
        f"{len(seams['h'])} seam blocks"
    )
    for key, name, unit in (("h", "height error", "um"), ("l", "luminance ratio", "%")):
        sj, cj_ = np.array(seams[key]), np.array(ctrl[key])
        print(
            f"{name} jump across seams: median {np.median(sj):.3f} {unit}, "
            f"max {sj.max():.3f} {unit}; "
            f"control lines: median {np.median(cj_):.3f}, max {cj_.max():.3f}; "
            f"visibility (median seam / median control) {np.median(sj) / np.median(cj_):.2f}"
        )
    steps = [p.seam_step_um for p in plan.report.pairs if p.seam_step_um is not None]
    print(f"report seam_step_um: max {max(steps):.3f} um (target <= 2)")


if __name__ == "__main__":
    main()
