"""The component-wise ``gloss_geometry`` against the stacked-array formulas it replaced.

The reference below is the earlier implementation, kept verbatim in spirit:
(..., 3) vectors, (..., 4, 3) corner stacks, and the virtual rig's own
``ggx_slope_probability_in_polygon`` (Lambert's formula on the slope-space
polygon). Both run in float64; the outputs are float32, so they must agree to
float32 rounding. Eighth-tile grid of the as-built (SIMULATED) rig.
"""

from __future__ import annotations

import numpy as np
import pytest

from processing.reconstruct.geometry import TileGeometry
from processing.reconstruct.gloss import GlossGeometry, gloss_geometry, surface_normals
from processing.reconstruct.height_grid import FULL_PIXEL_MM, GridSpec, tile_grid
from processing.reconstruct.masks import smooth_height
from processing.virtual_rig.optics import ggx_slope_probability_in_polygon, smith_g1_ggx
from processing.virtual_rig.rig import perturbed_rig


def _reference(
    geometry: TileGeometry, grid: GridSpec, z_um: np.ndarray, normals: np.ndarray, alpha: np.ndarray
) -> dict[str, np.ndarray]:
    cam, panel = geometry.gloss, geometry.panel
    xs, ys = grid.centres()
    gx, gy = np.meshgrid(xs, ys)
    p = np.stack([gx, gy, z_um.astype(np.float64) * 1e-3], -1)
    n = normals.astype(np.float64)
    to_cam = cam.centre - p
    m = np.linalg.norm(to_cam, axis=-1)
    view = to_cam / m[..., None]
    ndv = np.clip(np.einsum("...i,...i", n, view), 1e-6, 1.0)
    mirror = 2.0 * ndv[..., None] * n - view
    pc, pn = panel.centre_mm, panel.normal
    rdn = mirror @ pn
    t = ((pc - p) @ pn) / np.where(rdn < -1e-9, rdn, -1e-9)
    hit = p + t[..., None] * mirror
    a, b = (hit - pc) @ panel.u_axis, (hit - pc) @ panel.v_axis
    on = (rdn < -1e-9) & (t > 0)
    on &= (np.abs(a) <= panel.size_mm[0] / 2) & (np.abs(b) <= panel.size_mm[1] / 2)
    k = np.where(rdn < -1e-9, t, np.linalg.norm(pc - p, axis=-1))
    e_s = np.cross(n, view)
    e_s /= np.maximum(np.linalg.norm(e_s, axis=-1, keepdims=True), 1e-12)
    xc = -view @ cam.R.T
    tan2 = (xc[..., 0] ** 2 + xc[..., 1] ** 2) / np.maximum(xc[..., 2] ** 2, 1e-12)
    # Panel coverage: half vectors to the corners, in slope space of the local frame.
    to_c = panel.corners()[None, None, :, :] - p[..., None, :]
    h_c = to_c / np.linalg.norm(to_c, axis=-1, keepdims=True) + view[..., None, :]
    h_c /= np.linalg.norm(h_c, axis=-1, keepdims=True)
    ref = np.zeros_like(n)
    ref[..., 0] = 1.0
    t1 = ref - np.einsum("...i,...i", ref, n)[..., None] * n
    t1 /= np.linalg.norm(t1, axis=-1, keepdims=True)
    t2 = np.cross(n, t1)
    h_n = np.einsum("...ki,...i->...k", h_c, n)
    slopes = np.stack(
        [
            np.einsum("...ki,...i->...k", h_c, t1) / h_n,
            np.einsum("...ki,...i->...k", h_c, t2) / h_n,
        ],
        axis=-1,
    )
    prob = ggx_slope_probability_in_polygon(slopes, alpha)
    return {
        "mirror_angle_rad": np.arccos(ndv),
        "path_mm": k + m,
        "s_angle_rad": np.arctan2(e_s @ cam.R[0], e_s @ cam.R[1]),
        "cos4": 1.0 / (1.0 + tan2) ** 2,
        "on_panel": on,
        "panel_coverage": prob * smith_g1_ggx(ndv, alpha) ** 2,
    }


@pytest.fixture(scope="module")
def eighth_tile() -> tuple[TileGeometry, GridSpec, np.ndarray, np.ndarray]:
    geo = TileGeometry.from_rig(perturbed_rig("eighth", seed=1))
    pixel_mm = FULL_PIXEL_MM * 8
    grid = tile_grid((geo.left, geo.right, geo.gloss), pixel_mm=pixel_mm)
    xs, ys = grid.centres()
    x, y = np.meshgrid(xs, ys)
    # Impasto-like relief up to ~35° of tilt (lobes cut by the panel's edge), plus pixel noise.
    rng = np.random.default_rng(0)
    z = 300 * np.sin(x / 3.0) * np.cos(y / 2.3) + 150 * np.sin(1.7 * x + y)
    z_um = (z + 5 * rng.standard_normal(z.shape)).astype(np.float32)
    normals = surface_normals(smooth_height(z_um, sigma_px=0.1 / pixel_mm), pixel_mm)
    return geo, grid, z_um, normals


def _assert_equal_to_float32(got: GlossGeometry, want: dict[str, np.ndarray]) -> None:
    assert np.array_equal(got.on_panel, want["on_panel"])
    for name in ("mirror_angle_rad", "path_mm", "s_angle_rad", "cos4", "panel_coverage"):
        g = getattr(got, name).astype(np.float64)
        w = want[name]
        # Float32 rounding of the same float64 value: at most half a float32 ulp apart,
        # and one ulp leaves room for a different float64 order of operations.
        ulp = np.spacing(np.abs(w).astype(np.float32)).astype(np.float64)
        assert np.all(np.abs(g - w) <= ulp), name


def test_gloss_geometry_equals_the_stacked_array_formulas_to_float32_rounding(
    eighth_tile: tuple[TileGeometry, GridSpec, np.ndarray, np.ndarray],
) -> None:
    geo, grid, z_um, normals = eighth_tile
    got = gloss_geometry(geo, grid, z_um, normals, roughness_alpha=0.05, block_rows=32)
    want = _reference(geo, grid, z_um, normals, np.full(z_um.shape, 0.05))
    cov = want["panel_coverage"]
    assert cov.min() < 0.01 and cov.max() > 0.9  # the relief spans cut and whole lobes
    _assert_equal_to_float32(got, want)


def test_gloss_geometry_with_a_roughness_map_and_two_threads_equals_the_formulas(
    eighth_tile: tuple[TileGeometry, GridSpec, np.ndarray, np.ndarray],
) -> None:
    geo, grid, z_um, normals = eighth_tile
    rows = slice(0, 96)  # a strip: the formulas are per point
    sub = GridSpec(grid.origin_x_mm, grid.origin_y_mm, grid.pixel_mm, 96, grid.cols)
    alpha = np.linspace(0.02, 0.3, 96 * grid.cols).reshape(96, grid.cols).astype(np.float32)
    got = gloss_geometry(
        geo, sub, z_um[rows], normals[rows], roughness_alpha=alpha, block_rows=7, threads=2
    )
    want = _reference(geo, sub, z_um[rows], normals[rows], alpha.astype(np.float64))
    _assert_equal_to_float32(got, want)
