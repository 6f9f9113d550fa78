"""The true specular peak of SIMULATED paintings, and the lobe-off-panel test of the gloss."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from processing.reconstruct.geometry import TileGeometry
from processing.reconstruct.gloss import DEFAULT_MIN_LOBE_SHARE, gloss_geometry
from processing.reconstruct.height_grid import FULL_PIXEL_MM, tile_grid
from processing.synthetic.paintings import make_painting
from processing.virtual_rig import gloss_buffers, perturbed_rig, prepare_scene
from processing.virtual_rig.specular_peak import flat_patch_lobe_share, specular_peak


def test_specular_peak_follows_the_renderers_flat_patch_response() -> None:
    """The peak's α dependence is the renderer's: the tile-centre pixel of flat tiles."""
    rig = perturbed_rig("sixteenth", seed=1)
    base = make_painting("flat", size_mm=(250.0, 150.0), pixel_mm=0.5, seed=5)
    base = base.moved_to(-125.0, -75.0)
    u, v = rig.cam_gloss.project(np.array([[0.0, 0.0, 0.0]]))[0]
    col, row = round(u), round(v)
    alphas = np.array([0.03, 0.1, 0.3])
    rendered = []
    for a in alphas:
        t = replace(
            base,
            specular=np.full_like(base.specular, 0.5),
            roughness=np.full_like(base.roughness, a),
        )
        buf = gloss_buffers(prepare_scene(t, rig, (0.0, 0.0)))
        rendered.append(float(buf.spec_s[row, col] + buf.spec_p[row, col]))
    share = flat_patch_lobe_share(rig, alphas)
    np.testing.assert_allclose(np.array(rendered) / rendered[0], share / share[0], rtol=1e-3)
    peak = specular_peak(np.full(3, 0.5), alphas, rig)
    np.testing.assert_allclose(peak, 0.5 * share, rtol=1e-4)


def test_specular_peak_of_a_mirror_is_its_weight_and_falls_with_roughness() -> None:
    rig = perturbed_rig("sixteenth", seed=1)
    alphas = np.geomspace(1e-3, 1.0, 50)
    share = flat_patch_lobe_share(rig, alphas)
    assert share[0] == pytest.approx(1.0, abs=1e-3)
    assert np.all(np.diff(share) < 0)
    with pytest.raises(ValueError, match="differ in shape"):
        specular_peak(np.ones((2, 2)), np.ones((2, 3)), rig)


def test_a_mirror_lobe_pushed_off_the_panel_by_relief_is_not_measured() -> None:
    rig = perturbed_rig("sixteenth", seed=1)
    geo = TileGeometry.from_rig(rig)
    grid = tile_grid((geo.left, geo.right, geo.gloss), pixel_mm=FULL_PIXEL_MM * 16)
    z = np.zeros((grid.rows, grid.cols), np.float32)
    flat = np.zeros((grid.rows, grid.cols, 3), np.float32)
    flat[..., 2] = 1.0
    gg = gloss_geometry(geo, grid, z, flat)
    assert not gg.lobe_off_panel(DEFAULT_MIN_LOBE_SHARE).any()  # the whole flat tile counts
    for tilt_deg, expect_off in ((2.0, False), (8.0, True)):
        n = flat.copy()
        t = np.radians(tilt_deg)
        n[..., 0], n[..., 2] = np.sin(t), np.cos(t)  # towards the panel (+x)
        off = gloss_geometry(geo, grid, z, n).lobe_off_panel(DEFAULT_MIN_LOBE_SHARE)
        assert bool(off[grid.rows // 2, grid.cols // 2]) is expect_off
