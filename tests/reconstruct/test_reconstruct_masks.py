"""Normal and shadow masks and the two infills, on synthetic height and gloss maps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from processing.reconstruct.gloss import surface_normals
from processing.reconstruct.height_grid import GridSpec
from processing.reconstruct.infill import local_max_infill, poisson_infill
from processing.reconstruct.masks import horizon_mask, normal_mask


def test_normal_mask_marks_slopes_steeper_than_ten_degrees() -> None:
    px = 0.025
    x = np.arange(200) * px
    frac = []
    for slope in (5.0, 9.5, 10.5, 20.0):
        z = np.repeat((np.tan(np.radians(slope)) * x * 1000.0)[None, :], 10, 0)  # µm
        m = normal_mask(surface_normals(z.astype(np.float32), px), np.array([0.0, 0.0, 1.0]))
        frac.append(float(m.mean()))
    assert frac == [0.0, 0.0, 1.0, 1.0]


def test_shadow_of_a_step_has_the_length_the_light_elevation_gives() -> None:
    grid = GridSpec(0.0, 0.0, 0.05, 40, 400)
    z = np.zeros((40, 400), np.float32)
    z[:, 300:] = 1000.0  # a 1 mm wall facing -x, the light far away at +x
    elevation = math.radians(35.0)
    light = np.array([1e5, 1.0, 1e5 * math.tan(elevation)])
    shadow = horizon_mask(z, grid, light)
    length_mm = shadow[20, :300].sum() * grid.pixel_mm
    assert length_mm == pytest.approx(1.0 / math.tan(elevation), abs=2 * grid.pixel_mm)
    assert not shadow[:, 300:].any()


def test_local_max_infill_takes_the_largest_unmasked_value_within_the_radius() -> None:
    g = np.ones((101, 101), np.float32)
    g[50, 80] = 5.0  # 30 px right of the masked block's centre (50, 50)
    g[50, 20] = 9.0  # 30 px left of it
    mask = np.zeros_like(g, bool)
    mask[45:56, 45:56] = True
    out = local_max_infill(g, mask, radius_px=28.0)
    assert out[50, 50] == 1.0  # both peaks are 30 px away: out of reach
    out = local_max_infill(g, mask, radius_px=40.0)
    assert out[50, 50] == 9.0
    assert (out[~mask] == g[~mask]).all()


def test_poisson_infill_reproduces_a_linear_field() -> None:
    yy, xx = np.mgrid[0:60, 0:80].astype(np.float32)
    g = 0.5 * xx + 0.25 * yy + 3.0
    mask = np.zeros(g.shape, bool)
    mask[20:40, 30:55] = True
    holed = np.where(mask, np.float32(np.nan), g)
    out = poisson_infill(holed, mask)
    assert np.abs(out - g).max() < 1e-3
