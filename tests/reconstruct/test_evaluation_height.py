"""The height truths of evaluation.py: the point truth and the truth as the pipeline samples it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from rig_scenes import Scene, painting

from processing.reconstruct.evaluation import (
    height_errors,
    height_truth_on_grid,
    rendered_footprint_mm,
    seen_height_truth,
)
from processing.reconstruct.geometry import TileGeometry
from processing.reconstruct.height import reconstruct_height
from processing.reconstruct.height_grid import FULL_PIXEL_MM, tile_grid
from processing.virtual_rig import perturbed_rig
from processing.virtual_rig.render import footprint_bounds
from processing.virtual_rig.surface import surface_maps


def test_point_truth_is_the_rendered_surface_at_the_grid_points(sunflowers_clean: Scene) -> None:
    scene = sunflowers_clean
    grid = scene.grid()
    rig = scene.rig
    fp = rendered_footprint_mm(rig)
    # The renderer blurs with its finest camera (the gloss camera), not the left one.
    assert fp == min(c.footprint_mm() for c in (rig.cam_left, rig.cam_right, rig.cam_gloss))
    assert fp < rig.cam_left.footprint_mm()
    z_max = float(scene.truth.height_um.max()) * 1e-3
    bounds = footprint_bounds((rig.cam_left, rig.cam_right, rig.cam_gloss), z_max)
    maps = surface_maps(scene.truth, bounds, footprint_mm=fp)
    xs, ys = grid.centres()
    gx, gy = np.meshgrid(xs, ys)
    rendered = maps.height_at(gx, gy) * 1000.0
    point = height_truth_on_grid(scene.truth, rig, grid)
    print(f"point truth vs rendered surface: max {np.abs(point - rendered).max():.2e} um")
    assert np.abs(point - rendered).max() < 0.01


def test_seen_truth_equals_the_point_truth_on_a_ramp() -> None:
    # Bilinear resampling is exact on a plane: the sampling floor vanishes.
    base = painting("flat")
    rows, cols = base.shape
    ramp = np.linspace(0.0, 800.0, cols, dtype=np.float32)[None, :].repeat(rows, 0)
    ramp += np.linspace(0.0, 300.0, rows, dtype=np.float32)[:, None]
    truth = replace(base, height_um=np.ascontiguousarray(ramp))
    rig = perturbed_rig("sixteenth", seed=1)
    g = TileGeometry.from_rig(rig)
    grid = tile_grid((g.left, g.right, g.gloss), pixel_mm=FULL_PIXEL_MM / rig.preset.scale)
    seen = seen_height_truth(truth, rig, grid)
    point = height_truth_on_grid(truth, rig, grid)
    d = np.abs(seen - point)[2:-2, 2:-2]
    print(f"ramp: seen - point truth max {np.nanmax(d):.3f} um, NaN {np.isnan(d).mean():.2%}")
    assert np.isfinite(d).all()
    assert np.nanmax(d) < 0.5


def test_a_noise_free_measurement_is_nearer_the_seen_truth(sunflowers_clean: Scene) -> None:
    # On relief finer than the camera's pixels, the seen truth differs from the point
    # truth (the measurand's floor); a noise-free reconstruction of the well-lit pixels
    # follows the seen truth, not the point truth.
    scene = sunflowers_clean
    grid = scene.grid()
    res = reconstruct_height(scene.frame, scene.fringes, scene.geometry, grid, sensor=scene.sensor)
    point = height_truth_on_grid(scene.truth, scene.rig, grid)
    seen = seen_height_truth(scene.truth, scene.rig, grid)
    good = res.valid & (res.quality >= 0.5) & np.isfinite(seen)
    floor = float(np.sqrt(np.mean((seen - point)[good] ** 2)))
    to_point = height_errors(res.z_um, point, good, grid).rmse_um
    to_seen = height_errors(res.z_um, seen, good, grid).rmse_um
    print(f"floor {floor:.2f} um; measured vs point {to_point:.2f} um, vs seen {to_seen:.2f} um")
    assert floor > 1.0
    assert to_seen < 0.75 * to_point


def test_height_errors_over_no_pixel_are_nan_not_an_error() -> None:
    from processing.reconstruct.height_grid import GridSpec

    grid = GridSpec(origin_x_mm=0.0, origin_y_mm=0.0, pixel_mm=0.2, rows=8, cols=10)
    z = np.ones((8, 10), np.float32)
    none = np.zeros((8, 10), bool)  # e.g. no steep relief on a flat tile
    e = height_errors(z, z * 0, none, grid)
    assert all(np.isnan(v) for v in vars(e).values())
    some = none.copy()
    some[2:5, 3:7] = True
    assert height_errors(z, z * 0, some, grid).rmse_um == 1.0  # the usable case is unchanged
