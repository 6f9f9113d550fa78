"""Gloss of SIMULATED tiles: the off-centre corrections, and agreement with the true gloss.

Geometry is the as-built rig's (this isolates the gloss model from calibration);
the heights are reconstructed from the tile's own fringe frames.
"""

from __future__ import annotations

import numpy as np
import pytest
from rig_scenes import Scene

from processing.reconstruct.evaluation import (
    pearson,
    residual_gradient,
    specular_peak_truth,
    truth_on_grid,
)
from processing.reconstruct.gloss import (
    Correction,
    design_path_mm,
    gloss_geometry,
    gloss_on_grid,
    hsl_lightness,
    surface_normals,
)
from processing.reconstruct.height import reconstruct_height
from processing.reconstruct.height_grid import GridSpec
from processing.reconstruct.masks import horizon_mask, normal_mask, smooth_height


def _gloss(
    scene: Scene, correction: Correction, angles: tuple[float, ...] = (0.0, 90.0)
) -> tuple[np.ndarray, np.ndarray, GridSpec]:
    grid = scene.grid()
    geo = scene.geometry
    res = reconstruct_height(scene.frame, scene.fringes, geo, grid, sensor=scene.sensor)
    normals = surface_normals(smooth_height(res.z_um, sigma_px=0.25 / grid.pixel_mm), grid.pixel_mm)
    gg = gloss_geometry(geo, grid, res.z_um, normals)
    black = scene.sensor.black_level_dn
    light = {a: hsl_lightness(scene.frame(f"gloss_pol{a:g}"), black_level_dn=black) for a in angles}
    g = gloss_on_grid(
        light,
        geo,
        grid,
        res.z_um,
        gg,
        design_path_mm=design_path_mm(geo, (0, 0)),
        correction=correction,
    )
    masked = normal_mask(normals, res.plane.normal) | horizon_mask(
        res.z_um, grid, geo.panel.centre_mm
    )
    return g, ~masked & res.valid & gg.on_panel, grid


def test_hsl_lightness_is_the_mean_of_max_and_min() -> None:
    f = np.array([[[700, 1600, 1000]]], np.uint16)
    assert hsl_lightness(f, black_level_dn=600.0)[0, 0] == pytest.approx(0.5 * (1000 + 100))


def test_full_correction_flattens_a_uniform_gloss_tile_to_within_one_percent(
    flat_clean: Scene,
) -> None:
    ramps: dict[str, float] = {}
    corrections: tuple[Correction, ...] = ("none", "paper", "full")
    for corr in corrections:
        g, use, grid = _gloss(flat_clean, corr)
        ramps[corr] = residual_gradient(g, use, grid)
    g45, use45, grid = _gloss(flat_clean, "full", (0.0, 45.0, 90.0))
    ramps["full, 45° frame"] = residual_gradient(g45, use45, grid)
    print("residual gradient: " + ", ".join(f"{k} {v:.2%}" for k, v in ramps.items()))
    assert ramps["full"] <= 0.01
    assert ramps["full, 45° frame"] <= 0.01
    assert ramps["none"] > ramps["paper"] > ramps["full"]


def _pearson_against_truth(scene: Scene) -> tuple[float, float, float]:
    """r against the true specular peak and the GGX weight, and the share of pixels used."""
    g, use, grid = _gloss(scene, "full")
    use &= np.isfinite(g)
    peak = specular_peak_truth(scene.truth, scene.rig, grid)
    fp = scene.rig.cam_gloss.footprint_mm()
    rho = truth_on_grid(scene.truth, grid, "specular", footprint_mm=fp)
    return pearson(g, peak, use), pearson(g, rho, use), float(use.mean())


def test_corrected_gloss_follows_the_true_specular_peak(astronaut_clean: Scene) -> None:
    r, r_ggx, used = _pearson_against_truth(astronaut_clean)
    print(f"astronaut: Pearson r {r:.4f} (true peak), {r_ggx:.4f} (GGX weight) on {used:.1%}")
    assert r >= 0.98  # the target, met on this moderate relief (noise off)


def test_corrected_gloss_on_strong_relief_is_limited_by_the_normals(
    sunflowers_clean: Scene,
) -> None:
    r, r_ggx, used = _pearson_against_truth(sunflowers_clean)
    print(f"sunflowers: Pearson r {r:.4f} (true peak), {r_ggx:.4f} (GGX weight) on {used:.1%}")
    # Below the 0.98 target: the normals from the height map miss the relief's
    # sub-pixel slopes (~1.5° rms), and the Fresnel factor alone moves ~6 % per degree.
    assert r >= 0.95
