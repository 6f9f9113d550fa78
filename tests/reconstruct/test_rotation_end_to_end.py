"""Rotation consistency end to end: a SIMULATED painting rendered upright and turned 180°, 1/16.

Both tiles are reconstructed from their own frames (as-built geometry, noise
off, about 10 s in all); the comparison registers them from their heights alone.
"""

from __future__ import annotations

import numpy as np
import pytest

from processing.reconstruct.geometry import TileGeometry
from processing.reconstruct.height import FringeSet, SensorParams
from processing.reconstruct.rotation_consistency import RotatedScan, rotation_consistency
from processing.reconstruct.tile_pipeline import TileCalibration, reconstruct_tile
from processing.synthetic.paintings import make_painting
from processing.virtual_rig import PatternSet, perturbed_rig, render_tile, tile_routine


def test_an_upright_and_a_turned_scan_register_where_the_geometry_says_and_agree() -> None:
    upright = make_painting("sunflowers", size_mm=(100.0, 100.0), pixel_mm=0.4, seed=5)
    upright = upright.moved_to(-50.0, -50.0)  # centred on the stage origin: turns about it
    rig = perturbed_rig("sixteenth", seed=1)
    s = rig.sensor
    cal = TileCalibration(
        TileGeometry.from_rig(rig),
        SensorParams(
            black_level_dn=s.black_level_dn,
            saturation_dn=s.max_dn,
            gain_e_per_dn=s.gain_e_per_dn,
            read_noise_e=s.read_noise_e,
        ),
        None,
        "as-built rig",
    )
    patterns = PatternSet.paper()
    routine = tile_routine(patterns)
    scans = []
    for rot in (0, 180):
        frames = {
            spec.name: f
            for spec, f in render_tile(
                upright.rotated(rot), rig, (0.0, 0.0), routine, seed=3 + rot, noise=False
            )
        }
        p = reconstruct_tile(
            frames.__getitem__,
            tile_id="r00_c00",
            fringes=FringeSet(patterns.periods, patterns.steps),
            polarizer_angles=(0.0, 90.0),
            stage_mm=(0.0, 0.0),
            calibration=cal,
        )
        h = p.height
        z = np.where(h.valid, h.z_um - float(h.z_um[h.valid].mean()), 0.0).astype(np.float32)
        scans.append(RotatedScan(rot, p.gloss, p.mask_normal | p.mask_shadow, h.valid, z[None]))
    g = h.grid
    res = rotation_consistency(scans, pixel_mm=g.pixel_mm, margin_px=3)
    # Turned 180° about the world origin, the grid's pixel (r, c) sees what the upright
    # grid's pixel (-2 y0 / p - rows + r, -2 x0 / p - cols + c) sees, with (x0, y0) its corner.
    expect = (-2 * g.origin_y_mm / g.pixel_mm - g.rows, -2 * g.origin_x_mm / g.pixel_mm - g.cols)
    assert res.registrations[180].shift_px == pytest.approx(expect, abs=0.2)
    (pair,) = res.pairs
    assert pair.unmasked.n_px > 0.4 * g.rows * g.cols
    # Unrelated maps of that spread would differ by sqrt(2) times it; here the two scans agree.
    spread = float(np.mean(list(res.spread_pct.values())))
    assert pair.unmasked.std_pct < 0.6 * spread
    assert abs(pair.unmasked.mean_pct) < 0.1 * spread
