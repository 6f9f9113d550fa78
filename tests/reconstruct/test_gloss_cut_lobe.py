"""The cut-lobe test of the gloss: low gloss where the mirror lobe nears the panel's edge."""

from __future__ import annotations

import numpy as np
from rig_scenes import Scene

from processing.reconstruct.evaluation import specular_peak_truth
from processing.reconstruct.gloss import (
    design_path_mm,
    gloss_geometry,
    gloss_on_grid,
    hsl_lightness,
    surface_normals,
)
from processing.reconstruct.height import reconstruct_height
from processing.reconstruct.masks import (
    cut_lobe_mask,
    normal_detail_rad,
    normal_mask,
    smooth_height,
)


def test_cut_lobe_mask_flags_gloss_far_below_its_local_maximum() -> None:
    gloss = np.ones((40, 60), np.float32)
    gloss[20, 10] = 0.3  # a lobe cut to 30 %
    gloss[10, 40] = 0.6  # within the ratio of its local maximum
    usable = np.ones(gloss.shape, bool)
    cut = cut_lobe_mask(gloss, usable, radius_px=5, ratio=0.5)
    assert cut[20, 10]
    assert cut.sum() == 1
    assert not cut_lobe_mask(gloss, usable, radius_px=5, ratio=0.0).any()  # off
    # With margins: only where the normal's uncertainty could carry the mirror ray off the panel.
    margin = np.full_like(gloss, np.radians(5.0))
    unsure = np.full_like(gloss, np.radians(1.0))
    assert not cut_lobe_mask(
        gloss, usable, radius_px=5, edge_margin_rad=margin, normal_uncertainty_rad=unsure
    ).any()  # 5° of margin > 3 × 1°
    unsure[20, 10] = np.radians(2.0)
    near = cut_lobe_mask(
        gloss, usable, radius_px=5, edge_margin_rad=margin, normal_uncertainty_rad=unsure
    )
    assert near[20, 10] and near.sum() == 1


def test_cut_lobe_mask_keeps_a_matte_passage_and_skips_unusable_pixels() -> None:
    gloss = np.ones((40, 60), np.float32)
    gloss[:, 30:] = 0.1  # a matte passage: its own neighbourhood is as dark as it is
    usable = np.ones(gloss.shape, bool)
    usable[:, 25:35] = False  # the edge band is masked (e.g. normal mask)
    gloss[5, 5] = np.nan
    cut = cut_lobe_mask(gloss, usable, radius_px=4, ratio=0.5)
    assert not cut.any()  # the masked band neither sets a maximum nor is flagged; NaN skipped
    usable[:] = True
    edge = cut_lobe_mask(gloss, usable, radius_px=4, ratio=0.5)
    assert edge.any() and not edge[:, :30].any() and not edge[:, 34:].any()  # only 4 px


def test_normal_detail_is_the_local_rms_angle_between_two_normal_maps() -> None:
    a = np.zeros((20, 20, 3), np.float32)
    a[..., 2] = 1.0
    b = a.copy()
    t = np.radians(4.0)
    b[::2, :, 0], b[::2, :, 2] = np.sin(t), np.cos(t)  # every other row turned by 4°
    d = normal_detail_rad(a, b, sigma_px=2.0)
    assert np.allclose(d[5:15, 5:15], t / np.sqrt(2.0), rtol=0.02)  # rms of 4° and 0°
    assert np.allclose(normal_detail_rad(a, a, sigma_px=2.0), 0.0, atol=1e-3)


def test_flagged_pixels_are_where_the_gloss_reads_far_below_the_true_peak(
    sunflowers_clean: Scene,
) -> None:
    scene = sunflowers_clean
    grid = scene.grid()
    geo = scene.geometry
    res = reconstruct_height(scene.frame, scene.fringes, geo, grid, sensor=scene.sensor)
    normals = surface_normals(smooth_height(res.z_um, sigma_px=0.25 / grid.pixel_mm), grid.pixel_mm)
    gg = gloss_geometry(geo, grid, res.z_um, normals)
    black = scene.sensor.black_level_dn
    light = {
        a: hsl_lightness(scene.frame(f"gloss_pol{a:g}"), black_level_dn=black) for a in (0.0, 90.0)
    }
    g = gloss_on_grid(light, geo, grid, res.z_um, gg, design_path_mm=design_path_mm(geo, (0, 0)))
    usable = res.valid & gg.on_panel & np.isfinite(g) & ~normal_mask(normals, res.plane.normal)
    detail = normal_detail_rad(normals, surface_normals(res.z_um, grid.pixel_mm), sigma_px=1.0)
    cut = cut_lobe_mask(
        g,
        usable,
        radius_px=1.0,
        edge_margin_rad=gg.edge_margin_rad,
        normal_uncertainty_rad=detail,
    )
    peak = specular_peak_truth(scene.truth, scene.rig, grid)
    ok = usable & (peak > 0.02)
    ratio = g / peak * (np.median(peak[ok]) / np.median(g[ok]))  # 1 = reads the truth
    flagged, kept = np.median(ratio[ok & cut]), np.median(ratio[ok & ~cut])
    print(
        f"cut-lobe test flags {(cut & usable).sum() / usable.sum():.1%} of the usable pixels; "
        f"median gloss / true peak there {flagged:.2f}, elsewhere {kept:.2f}"
    )
    assert 0.0 < (cut & usable).sum() / usable.sum() < 0.1
    assert flagged < 0.8 * kept
