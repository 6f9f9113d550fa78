"""Benchmark: rotation consistency of the gloss (the paper's four scans at 0/90/180/270°).

For each painting (Sunflowers-like impasto, then the astronaut's moderate relief),
a SIMULATED session scans it four times, turned 90° counter-clockwise each time,
one tile per rotation: the painting is 100 x 100 mm, the tile's maps 172 x 81 mm,
so the central ~75 x 75 mm of the painting lies in every tile and is compared.
Every archive is calibrated from its own calibration frames and processed by the
pipeline (``process_tile``, ``write_tile``, as ``paintscan process``); the maps are
compared by ``processing.reconstruct.rotation_consistency`` (registered, no truth).

In-run baseline: the same frames and heights with the paper's correction alone
(e · f with the mirror angle of the flat painting plane: no plane-of-incidence /
Malus term, no panel-coverage term, no local-normal work; the same normal and
shadow masks and the paper's local-maximum infill).

Printed per painting: the table (μ, σ of I_a − I_b, % of the common range) for
the full correction and the baseline, both with the paper's min–max range and
with a 1–99 percentile range (min–max is set by a few extreme pixels, which
shrinks every % figure), σ against the paper's 10.9–12.1 %, wall and CPU times.

    .venv/bin/python bench/rotation_consistency.py [--preset sixteenth|eighth]
        [--paintings sunflowers,astronaut] [--out DIR] [--seed N]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import time
from pathlib import Path
from typing import cast

import numpy as np

PAPER_SIGMA_PCT = (10.92, 11.69, 11.61, 12.14, 11.13, 11.81)  # the paper's table, in its order
SIZE_MM = (100.0, 100.0)
ROTATIONS = (0, 90, 180, 270)


class _Clock:
    """Wall and CPU time (this process and its children) of a block."""

    def __init__(self) -> None:
        self.wall = 0.0
        self.cpu = 0.0

    def __enter__(self) -> _Clock:
        self._w = time.perf_counter()
        self._c = _cpu()
        return self

    def __exit__(self, *_: object) -> None:
        self.wall += time.perf_counter() - self._w
        self.cpu += _cpu() - self._c


def _cpu() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def _paper_baseline(products, archive, tile_id, cal, opts):  # type: ignore[no-untyped-def]
    """The paper's e · f gloss of one tile (flat painting plane), infilled, and its infill mask."""
    from processing.reconstruct.gloss import (
        design_path_mm,
        gloss_geometry,
        gloss_on_grid,
        hsl_lightness,
    )
    from processing.reconstruct.infill import local_max_infill

    h = products.height
    grid = h.grid
    geo = cal.geometry.at_stage(products.stage_mm)
    flat = np.empty((grid.rows, grid.cols, 3), np.float32)
    flat[...] = np.asarray(h.plane.normal, np.float32)
    gg = gloss_geometry(geo, grid, h.z_um, flat, roughness_alpha=opts.roughness_alpha)
    tile = archive.tile(tile_id)
    light = {
        a: hsl_lightness(tile.frame(f"gloss_pol{a:g}"), black_level_dn=cal.sensor.black_level_dn)
        for a in (0.0, 90.0)
    }
    g = gloss_on_grid(
        light,
        geo,
        grid,
        h.z_um,
        gg,
        design_path_mm=design_path_mm(geo, products.stage_mm),
        correction="paper",
    )
    masked = products.mask_normal | products.mask_shadow | ~gg.on_panel | ~np.isfinite(g)
    radius = opts.infill_radius_full_px * cal.geometry.preset_scale
    return local_max_infill(g, masked, radius_px=radius), masked


def _scan_painting(kind: str, preset: str, out: Path, seed: int, noise: bool) -> dict[str, object]:
    from processing.archive.reader import open_archive
    from processing.calibration.solve import solve_calibration, write_solution
    from processing.cli_rotation import load_scan, scan_from_arrays
    from processing.reconstruct.rotation_consistency import RotatedScan
    from processing.reconstruct.tile_pipeline import (
        ProcessOptions,
        default_calibration_path,
        load_tile_calibration,
        process_tile,
        write_tile,
    )
    from processing.synthetic.paintings import PaintingKind
    from processing.synthetic.simulate_scan import SimulationRequest, simulate_scan

    root = out / f"{preset}_{kind}{'' if noise else '_noise_free'}"
    if root.exists():
        shutil.rmtree(root)
    clocks = {k: _Clock() for k in ("simulate", "calibrate", "process", "compare")}
    with clocks["simulate"]:
        simulate_scan(
            SimulationRequest(
                out=root,
                preset=preset,
                painting=cast(PaintingKind, kind),
                size_mm=SIZE_MM,
                rotations=ROTATIONS,
                seed=seed,
                workers=2,
                noise=noise,
                contact_sheet=False,
            )
        )
    full: list[RotatedScan] = []
    on_disk: list[RotatedScan] = []
    paper: list[RotatedScan] = []
    opts = ProcessOptions()
    for rot in ROTATIONS:
        path = root / f"rot{rot:03d}"
        arc = open_archive(path)
        with clocks["calibrate"]:
            cal_path = default_calibration_path(arc)
            write_solution(solve_calibration(arc), cal_path)
        (tile,) = arc.manifest.grid.tiles
        with clocks["process"]:
            cal = load_tile_calibration(arc, cal_path)
            products = process_tile(arc, tile.id, cal, opts)
            write_tile(path / "tile_maps" / tile.id, products, row=0, col=0, simulated=True)
            baseline, baseline_masked = _paper_baseline(products, arc, tile.id, cal, opts)
        with clocks["compare"]:
            on_disk.append(load_scan(path, None)[0])
            assert products.color_linear is not None
            color = products.color_linear.astype(np.float32)
            h = products.height
            full.append(
                scan_from_arrays(
                    rot, color, h.z_um, products.gloss, products.mask_infilled, h.valid
                )
            )
            paper.append(scan_from_arrays(rot, color, h.z_um, baseline, baseline_masked, h.valid))
        pixel_mm = products.height.grid.pixel_mm
    return {
        "full": full,
        "on_disk": on_disk,
        "paper": paper,
        "pixel_mm": pixel_mm,
        "clocks": clocks,
    }


def _table(name: str, scans, pixel_mm: float, pct: tuple[float, float]):  # type: ignore[no-untyped-def]
    from processing.reconstruct.rotation_consistency import rotation_consistency

    res = rotation_consistency(
        scans,
        pixel_mm=pixel_mm,
        margin_px=round(1.0 / pixel_mm),
        low_percentile=pct[0],
        high_percentile=pct[1],
    )
    sig = [p.unmasked.std_pct for p in res.pairs]
    sig_all = [p.all.std_pct for p in res.pairs]
    print(f"  {name}, range percentiles {pct[0]:g}-{pct[1]:g}:")
    print("    pair         mu      sigma    mean|d|   mu(all) sigma(all)  paper sigma")
    for p, ps in zip(res.pairs, PAPER_SIGMA_PCT, strict=True):
        u, a = p.unmasked, p.all
        print(
            f"    {p.label:10s} {u.mean_pct:+6.2f} % {u.std_pct:6.2f} % {u.mean_abs_pct:6.2f} %"
            f"  {a.mean_pct:+6.2f} % {a.std_pct:6.2f} %     {ps:5.2f} %"
        )
    spread = ", ".join(f"{v:.1f}" for v in res.spread_pct.values())
    shifts = "; ".join(
        f"{r}: {g.shift_px[0]:+.2f},{g.shift_px[1]:+.2f}" for r, g in res.registrations.items()
    )
    rel = max(sig) / float(np.mean(list(res.spread_pct.values())))
    print(
        f"    sigma max {max(sig):.2f} % (all pixels {max(sig_all):.2f} %), "
        f"ratio to the paper's 10.9-12.1 %: {max(sig) / 12.14:.2f}-{min(sig) / 10.92:.2f}; "
        f"region {res.region_px} px; gloss sigma per scan {spread} % "
        f"(sigma max / gloss sigma = {rel:.2f}, range-independent; ~1.41 = unrelated maps)"
    )
    print(f"    registration shifts px {shifts}")
    return max(sig), max(sig_all), rel


def main() -> None:
    """Run the benchmark and print its figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="sixteenth", choices=["sixteenth", "eighth", "full"])
    ap.add_argument("--paintings", default="sunflowers,astronaut")
    ap.add_argument("--out", type=Path, default=Path("/tmp/paintscan-bench-rotation"))
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--noise-free", action="store_true", help="render without sensor noise")
    args = ap.parse_args()
    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=False
    ).stdout.strip()
    noise = "noise off" if args.noise_free else "sensor noise on"
    print(f"SIMULATED, preset {args.preset}, {noise}, commit {commit}, load {os.getloadavg()}")
    summary = []
    for kind in args.paintings.split(","):
        run = _scan_painting(kind, args.preset, args.out, args.seed, not args.noise_free)
        print(f"{kind}: 4 rotations x 1 tile, {SIZE_MM[0]:g} x {SIZE_MM[1]:g} mm painting")
        out = {}
        labels = {
            "full": "full correction (pipeline), every infilled pixel counted as masked",
            "on_disk": "full correction read from the tile maps (only normal/shadow masks there)",
            "paper": "paper's e*f alone (baseline)",
        }
        for name, label in labels.items():
            for pct in ((0.0, 100.0), (1.0, 99.0)):
                out[name, pct] = _table(label, run[name], float(run["pixel_mm"]), pct)  # type: ignore[arg-type]
        for pct in ((0.0, 100.0), (1.0, 99.0)):
            f, p = out["full", pct][0], out["paper", pct][0]
            fr, pr = out["full", pct][2], out["paper", pct][2]
            met = "met" if f <= 5.0 else "NOT met"
            print(
                f"  range {pct[0]:g}-{pct[1]:g}: sigma max full {f:.2f} % vs baseline {p:.2f} % "
                f"(ratio {f / p:.2f}; sigma/spread {fr:.2f} vs {pr:.2f}); target <= 5 %: {met}"
            )
        clocks = run["clocks"]
        times = ", ".join(
            f"{k} {c.wall:.0f} s wall / {c.cpu:.0f} s CPU"
            for k, c in clocks.items()  # type: ignore[attr-defined]
        )
        print(f"  time: {times}; load {os.getloadavg()}")
        summary.append((kind, out))
    print("summary (sigma max, unmasked / all pixels; sigma max / gloss sigma):")
    for kind, out in summary:
        for (name, pct), (s, sa, rel) in out.items():
            print(
                f"  {kind:10s} {name:7s} range {pct[0]:g}-{pct[1]:g}: {s:.2f} % / {sa:.2f} %;"
                f" {rel:.2f}"
            )


if __name__ == "__main__":
    main()
