"""The gloss step's Numba kernels against the plain NumPy forms they replaced.

Each reference below is the NumPy code the kernel took over (component-wise
float64, in the same order of operations), so the kernels must return the same
bits, except where a libm transcendental (arccos, arctan2) may differ from
NumPy's by an ulp: those outputs must agree to one float32 ulp.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from processing.reconstruct import photometric_normals as pn
from processing.reconstruct.geometry import TileGeometry
from processing.reconstruct.gloss import (
    GlossGeometry,
    _panel_coverage,
    _reference_coverage,
    gloss_geometry,
    normals_from_slopes,
    surface_normals,
)
from processing.reconstruct.gloss_denoise import (
    fresnel_log_slope,
    relative_noise,
)
from processing.reconstruct.height_grid import FULL_PIXEL_MM, GridSpec, tile_grid
from processing.reconstruct.masks import (
    EXACT_STEPS,
    horizon_mask,
    normal_detail_rad,
    smooth_height,
)
from processing.virtual_rig.rig import perturbed_rig


@np.errstate(all="ignore")  # NaN and ±inf inputs
def _numpy_gloss_geometry(
    geometry: TileGeometry, grid: GridSpec, z_um: np.ndarray, normals: np.ndarray, alpha: float
) -> GlossGeometry:
    """The NumPy ``gloss_geometry`` of commit d76247f, on the whole grid at once."""
    cam, panel = geometry.gloss, geometry.panel
    xs, ys = grid.centres()
    c = cam.centre
    corners = panel.corners()
    pc, pn = panel.centre_mm, panel.normal
    pu, pv = panel.u_axis, panel.v_axis
    half_u, half_v = panel.size_mm[0] / 2, panel.size_mm[1] / 2
    r_cam = cam.R
    px = xs[None, :]
    py = ys[:, None]
    pz = np.nan_to_num(z_um.astype(np.float64)) * 1e-3
    nrm = normals.astype(np.float64)
    nx, ny, nz = nrm[..., 0], nrm[..., 1], nrm[..., 2]
    vx, vy, vz = c[0] - px, c[1] - py, c[2] - pz
    m = np.sqrt(vx * vx + vy * vy + vz * vz)
    vx, vy, vz = vx / m, vy / m, vz / m
    ndv = np.clip(nx * vx + ny * vy + nz * vz, 1e-6, 1.0)
    two = 2.0 * ndv
    rx, ry, rz = two * nx - vx, two * ny - vy, two * nz - vz
    rdn = rx * pn[0] + ry * pn[1] + rz * pn[2]
    dx, dy, dz = pc[0] - px, pc[1] - py, pc[2] - pz
    front = rdn < -1e-9
    t = (dx * pn[0] + dy * pn[1] + dz * pn[2]) / np.where(front, rdn, -1e-9)
    hx, hy, hz = t * rx - dx, t * ry - dy, t * rz - dz
    on = front & (t > 0)
    margin_mm = np.minimum(
        half_u - np.abs(hx * pu[0] + hy * pu[1] + hz * pu[2]),
        half_v - np.abs(hx * pv[0] + hy * pv[1] + hz * pv[2]),
    )
    on &= margin_mm >= 0.0
    k = np.where(front, t, np.sqrt(dx * dx + dy * dy + dz * dz))
    sx, sy, sz = ny * vz - nz * vy, nz * vx - nx * vz, nx * vy - ny * vx
    xc = [-(vx * r_cam[i, 0] + vy * r_cam[i, 1] + vz * r_cam[i, 2]) for i in range(3)]
    tan2 = (xc[0] * xc[0] + xc[1] * xc[1]) / np.maximum(xc[2] * xc[2], 1e-12)
    a = np.full(ndv.shape, alpha)
    return GlossGeometry(
        mirror_angle_rad=np.arccos(ndv).astype(np.float32),
        path_mm=(k + m).astype(np.float32),
        s_angle_rad=np.arctan2(
            sx * r_cam[0, 0] + sy * r_cam[0, 1] + sz * r_cam[0, 2],
            sx * r_cam[1, 0] + sy * r_cam[1, 1] + sz * r_cam[1, 2],
        ).astype(np.float32),
        cos4=(1.0 / (1.0 + tan2) ** 2).astype(np.float32),
        on_panel=on,
        panel_coverage=_panel_coverage(
            (px + 0 * pz, py + 0 * pz, pz), (nx, ny, nz), (vx, vy, vz), ndv, corners, a
        ),
        edge_margin_rad=np.where(on, 0.5 * margin_mm / np.maximum(t, 1e-9), -1.0).astype(
            np.float32
        ),
        reference_coverage=_reference_coverage(geometry, grid, alpha),
    )


@pytest.fixture(scope="module")
def eighth() -> tuple[TileGeometry, GridSpec, np.ndarray, np.ndarray]:
    """As-built eighth-tile rig, steep relief (cut and whole lobes) with NaN and ±inf holes."""
    geo = TileGeometry.from_rig(perturbed_rig("eighth", seed=1))
    pixel_mm = FULL_PIXEL_MM * 8
    grid = tile_grid((geo.left, geo.right, geo.gloss), pixel_mm=pixel_mm)
    xs, ys = grid.centres()
    x, y = np.meshgrid(xs, ys)
    rng = np.random.default_rng(3)
    z = 400 * np.sin(x / 2.0) * np.cos(y / 1.7) + 200 * np.sin(2.3 * x + y)
    z_um = (z + 5 * rng.standard_normal(z.shape)).astype(np.float32)
    normals = surface_normals(smooth_height(z_um, sigma_px=0.1 / pixel_mm), pixel_mm)
    # Holes: NaN heights (read as 0), ±inf heights, NaN normals, a normal along +x (t1 = 0).
    z_um[5, 7:40] = np.nan
    z_um[9, 3] = np.inf
    z_um[9, 4] = -np.inf
    normals[11, 20:30] = np.nan
    normals[13, 5] = (1.0, 0.0, 0.0)
    normals[13, 6] = (0.0, 0.0, -1.0)  # facing away: n · view clipped to 1e-6
    return geo, grid, z_um, normals


_EXACT = ("path_mm", "cos4", "on_panel", "edge_margin_rad")
_LIBM = ("mirror_angle_rad", "s_angle_rad", "panel_coverage")


def _assert_kernel_matches(got: GlossGeometry, want: GlossGeometry) -> None:
    for name in _EXACT:
        assert np.array_equal(getattr(got, name), getattr(want, name), equal_nan=True), name
    for name in _LIBM:
        g, w = getattr(got, name), getattr(want, name)
        assert np.array_equal(np.isnan(g), np.isnan(w)), name
        fin = np.isfinite(w)
        ulp = np.spacing(np.abs(w[fin]))
        assert np.all(np.abs(g[fin] - w[fin]) <= ulp), name


def test_gloss_geometry_kernel_equals_the_numpy_form_with_holes_and_any_blocks(
    eighth: tuple[TileGeometry, GridSpec, np.ndarray, np.ndarray],
) -> None:
    geo, grid, z_um, normals = eighth
    want = _numpy_gloss_geometry(geo, grid, z_um, normals, 0.05)
    assert want.on_panel.any() and not want.on_panel.all()  # on and off the panel
    assert np.isnan(want.panel_coverage).any()  # the NaN normals
    for block_rows, threads in ((256, 1), (7, 2)):
        got = gloss_geometry(
            geo, grid, z_um, normals, roughness_alpha=0.05, block_rows=block_rows, threads=threads
        )
        _assert_kernel_matches(got, want)


def test_gloss_geometry_kernel_equals_the_numpy_form_on_a_grid_narrower_than_a_block(
    eighth: tuple[TileGeometry, GridSpec, np.ndarray, np.ndarray],
) -> None:
    geo, grid, z_um, normals = eighth
    sub = GridSpec(grid.origin_x_mm, grid.origin_y_mm, grid.pixel_mm, 17, 300)  # 256 + 44
    z, n = z_um[:17, :300].copy(), normals[:17, :300].copy()
    want = _numpy_gloss_geometry(geo, sub, z, n, 0.2)
    _assert_kernel_matches(gloss_geometry(geo, sub, z, n, roughness_alpha=0.2), want)


# The per-pixel steps run in row strips on the tile's threads: each must give the
# whole-map formula's bytes for any strip count (rows not a multiple of the strip).


def _fused_slope_x_whole_map(g90, col, sx, sy, phi, ldir, usable, gain, sigma_px, h_sigma, gvar):  # type: ignore[no-untyped-def]
    """``fused_slope_x`` of commit d76247f (whole-map NumPy)."""
    ok = usable & (g90 > pn.MIN_SIGNAL_DN) & (col > pn.MIN_SIGNAL_DN)
    ok &= np.isfinite(g90) & np.isfinite(col)
    g = np.where(ok, g90, np.float32(1.0))
    c = np.where(ok, col, np.float32(1.0))
    ln_model, jac = pn.log_shading_ratio(sx, sy, phi, ldir)
    residual = np.where(ok, np.log(g) - np.log(c) - ln_model, np.float32(0.0))
    w = ok.astype(np.float32)
    residual -= pn._low_pass(residual, w, sigma_px)
    jac = np.where(np.abs(jac) > 0.1, jac, np.float32(0.1))
    delta = residual / jac
    if gvar is None:
        var = (1.0 / g + 1.0 / c) / np.float32(gain) / (jac * jac)
    else:
        gv = np.where(ok, gvar, np.float32(0.0))
        var = (gv / (g * g) + 1.0 / c / np.float32(gain)) / (jac * jac)
    var += np.float32(np.radians(pn.RATIO_FLOOR_DEG) ** 2)
    gy_c, gx_c = np.gradient(np.log(c))
    var += np.float32(pn.ALBEDO_EDGE_PX**2) * (gx_c * gx_c + gy_c * gy_c) / (jac * jac)
    h2 = np.float32(h_sigma**2)
    blend = np.where(ok, h2 / (h2 + var), np.float32(0.0))
    return np.asarray(sx + blend * delta, np.float32)


def _maps(rows: int, cols: int, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)

    def f32(a: np.ndarray) -> np.ndarray:
        return np.asarray(a, np.float32)

    g90 = f32(rng.uniform(-1.0, 400.0, (rows, cols)))
    col = f32(rng.uniform(-1.0, 900.0, (rows, cols)))
    g90[rows // 2, 5:9] = np.nan  # clipped samples
    col[rows - 1, :4] = np.nan
    phi = f32(rng.normal(0.0, 0.3, (rows, cols, 3)) + np.array([1.2, 0.0, 1.0]))
    ldir = f32(rng.normal(0.0, 0.05, (rows, cols, 3)) + np.array([0.0, 0.0, 1.0]))
    return {
        "g90": g90,
        "col": col,
        "sx": f32(rng.normal(0.0, 0.2, (rows, cols))),
        "sy": f32(rng.normal(0.0, 0.2, (rows, cols))),
        "phi": phi,
        "ldir": ldir,
        "usable": rng.random((rows, cols)) > 0.1,
        "gvar": f32(rng.uniform(0.0, 50.0, (rows, cols))),
    }


@pytest.mark.parametrize("rows", [2, 16, 17, 53])
@pytest.mark.parametrize("with_var", [False, True])
def test_fused_slope_x_in_strips_is_the_whole_map_formula_byte_for_byte(
    rows: int, with_var: bool
) -> None:
    m = _maps(rows, 37, seed=rows)
    gvar = m["gvar"] if with_var else None
    want = _fused_slope_x_whole_map(
        m["g90"], m["col"], m["sx"], m["sy"], m["phi"], m["ldir"], m["usable"], 3.0, 2.5, 0.03, gvar
    )
    for threads in (1, 2):
        got = pn.fused_slope_x(
            m["g90"],
            m["col"],
            m["sx"],
            m["sy"],
            m["phi"],
            m["ldir"],
            m["usable"],
            gain_e_per_dn=3.0,
            calibration_sigma_px=2.5,
            height_sigma_rad=0.03,
            gloss_var_dn2=gvar,
            threads=threads,
        )
        assert got.tobytes() == want.tobytes()
    assert not np.array_equal(want, m["sx"])  # the ratio moved the slopes


def test_normal_detail_and_relative_noise_in_strips_are_the_whole_map_formulas() -> None:
    rng = np.random.default_rng(5)
    rows, cols = 64 + 13, 29

    def unit(a: np.ndarray) -> np.ndarray:
        return np.asarray(a / np.linalg.norm(a, axis=-1, keepdims=True), np.float32)

    n = unit(rng.normal(0.0, 0.2, (rows, cols, 3)) + np.array([0.0, 0.0, 1.0]))
    fine = unit(n + rng.normal(0.0, 0.05, n.shape))
    fine[4, 4] = n[4, 4]  # angle 0 (dot may round above 1)
    fine[5, 5] = np.nan
    c = np.einsum("ijk,ijk->ij", n, fine, dtype=np.float32)
    ang2 = np.arccos(np.clip(c, -1.0, 1.0)) ** 2
    want_detail = np.sqrt(cv2.GaussianBlur(ang2, (0, 0), 2.0, borderType=cv2.BORDER_REFLECT))
    theta = np.asarray(rng.uniform(0.3, 1.4, (rows, cols)), np.float32)
    theta[7, 3] = np.nan
    nu = np.asarray(rng.uniform(0.0, 0.1, (rows, cols)), np.float32)
    unseen = 0.035
    want_noise = fresnel_log_slope(theta, 1.495) * np.sqrt(nu * nu + np.float32(unseen * unseen))
    for threads in (1, 2):
        got = normal_detail_rad(n, fine, sigma_px=2.0, threads=threads)
        assert got.tobytes() == want_detail.astype(np.float32).tobytes()
        got = relative_noise(theta, nu, refractive_index=1.495, unseen_rad=unseen, threads=threads)
        assert got.tobytes() == want_noise.astype(np.float32).tobytes()


def _horizon_whole_map(z_um, grid, light_mm):  # type: ignore[no-untyped-def]
    """``horizon_mask`` of commit d76247f (full-tile buffers per step)."""
    h = (z_um * np.float32(1e-3)).astype(np.float32)
    xs, ys = grid.centres()
    dx = (light_mm[0] - xs)[None, :].astype(np.float32)
    dy = (light_mm[1] - ys)[:, None].astype(np.float32)
    horiz = np.sqrt(dx * dx + dy * dy) + np.float32(1e-6)
    ux, uy = dx / horiz, dy / horiz
    drop = (np.float32(light_mm[2]) - h) / horiz * np.float32(grid.pixel_mm)
    n_steps = math.ceil(float(np.nanmax(h) - np.nanmin(h)) / max(float(drop.min()), 1e-6))
    col0 = np.arange(grid.cols, dtype=np.float32)[None, :]
    row0 = np.arange(grid.rows, dtype=np.float32)[:, None]

    def rise(a, k):  # type: ignore[no-untyped-def]
        kk = np.float32(k)
        seen = cv2.remap(
            a, col0 + kk * ux, row0 + kk * uy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )
        return seen - kk * drop

    horizon = np.full(h.shape, -np.inf, np.float32)
    exact = min(n_steps, EXACT_STEPS)
    for k in range(1, exact + 1):
        np.maximum(horizon, rise(h, k), out=horizon)
    m = exact
    while m < n_steps:
        np.maximum(horizon, rise(horizon, m), out=horizon)
        m *= 2
    return np.asarray(horizon > h + np.float32(1e-4))


def test_horizon_mask_in_strips_is_the_whole_map_form() -> None:
    rows, cols, px = 16 * 4 + 7, 83, 0.025
    grid = GridSpec(-1.0, -0.8, px, rows, cols)
    xs, ys = grid.centres()
    x, y = np.meshgrid(xs, ys)
    rng = np.random.default_rng(11)
    # Ridges 0.3 mm high, 0.2 mm wide: shadows of several pixels at a low light.
    z = 300 * np.exp(-(((x - 0.1) / 0.1) ** 2)) + 250 * np.exp(-(((y + 0.2) / 0.08) ** 2))
    z_um = np.asarray(z + rng.normal(0.0, 3.0, z.shape), np.float32)
    for light in (np.array([400.0, 30.0, 250.0]), np.array([-20.0, -300.0, 200.0])):
        want = _horizon_whole_map(z_um, grid, light)
        assert 0.02 < want.mean() < 0.5  # shadows from the exact and the doubling steps
        assert np.array_equal(horizon_mask(z_um, grid, light), want)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_normals_from_slopes_in_strips_is_the_stacked_formula(dtype: type) -> None:
    rng = np.random.default_rng(17)
    sx = rng.normal(0.0, 0.3, (64 + 9, 31)).astype(dtype)
    sy = rng.normal(0.0, 0.3, sx.shape).astype(dtype)
    sx[2, 2] = np.nan
    inv = 1.0 / np.sqrt(sx * sx + sy * sy + 1.0)
    want = np.stack([-sx * inv, -sy * inv, inv], axis=-1).astype(np.float32)
    for threads in (1, 2):
        got = normals_from_slopes(sx, sy, threads=threads)
        assert got.dtype == np.float32 and got.tobytes() == want.tobytes()
