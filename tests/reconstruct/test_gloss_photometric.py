"""Fine x-slopes from the shading ratio (photometric_normals): synthetic surfaces, known answers."""

from __future__ import annotations

import numpy as np
import pytest

from processing.reconstruct.height_grid import GridSpec
from processing.reconstruct.masks import smooth_height
from processing.reconstruct.photometric_normals import (
    MIN_SIGNAL_DN,
    RATIO_FLOOR_DEG,
    brightest_channel,
    fused_slope_x,
    light_directions,
    log_shading_ratio,
    panel_irradiance_vectors,
)
from processing.virtual_rig.optics import polygon_vector_irradiance

PIXEL_MM = 0.025
ROWS, COLS = 160, 240
#: The rig's panel: 280 mm square, centre ~445 mm away at 56° towards +x.
PANEL_CENTRE = np.array([370.0, 0.0, 247.0])
PROJECTOR = np.array([0.0, 0.0, 500.0])


def _grid() -> GridSpec:
    return GridSpec(origin_x_mm=-3.0, origin_y_mm=-2.0, pixel_mm=PIXEL_MM, rows=ROWS, cols=COLS)


def _panel_corners() -> np.ndarray:
    n = -PANEL_CENTRE / np.linalg.norm(PANEL_CENTRE)  # faces the tile centre
    u = np.array([0.0, 1.0, 0.0])
    v = np.cross(n, u)
    h = 140.0
    return np.array(
        [PANEL_CENTRE + a * h * u + b * h * v for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    )


def _surface() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Height (µm) with a broad bump and a fine x-ripple (0.1 mm period), and its true slopes."""
    xs = (np.arange(COLS) + 0.5) * PIXEL_MM
    ys = (np.arange(ROWS) + 0.5) * PIXEL_MM
    x, y = np.meshgrid(xs, ys)
    bump = 60.0 * np.exp(-(((x - 3.0) / 1.5) ** 2 + ((y - 2.0) / 1.2) ** 2))
    ripple = 1.2 * np.sin(2 * np.pi * x / 0.1) * (1.0 + 0.3 * np.sin(2 * np.pi * y / 1.7))
    z_um = (bump + ripple).astype(np.float32)
    gy, gx = np.gradient(z_um * 1e-3, PIXEL_MM)
    return z_um, gx.astype(np.float32), gy.astype(np.float32)


def _frames(
    sx: np.ndarray,
    sy: np.ndarray,
    phi: np.ndarray,
    ldir: np.ndarray,
    albedo_contrast: float = 0.15,
) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free diffuse images of both lights, with a smooth albedo and a smooth calibration."""
    x, y = np.meshgrid(np.linspace(0, 1, COLS), np.linspace(0, 1, ROWS))
    albedo = 0.2 + albedo_contrast * np.sin(5 * x) * np.cos(3 * y)
    k_cal = 1.0 + 0.3 * x  # flat field, illuminance, sensitivities
    inv = 1.0 / np.sqrt(sx * sx + sy * sy + 1.0)
    n = np.stack([-sx * inv, -sy * inv, inv], axis=-1)
    g90 = 3000.0 * k_cal * albedo * np.einsum("ijk,ijk->ij", n, phi)
    col = 4000.0 * albedo * np.einsum("ijk,ijk->ij", n, ldir)
    return g90.astype(np.float32), col.astype(np.float32)


def _fields() -> tuple[np.ndarray, np.ndarray]:
    z0 = np.zeros((ROWS, COLS), np.float32)
    return (
        panel_irradiance_vectors(_panel_corners(), _grid(), z0),
        light_directions(PROJECTOR, _grid(), z0),
    )


def _rms_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.sqrt(np.mean((np.arctan(a) - np.arctan(b)) ** 2))))


def test_the_model_derivative_is_the_x_slope_sensitivity_of_the_log_ratio() -> None:
    phi, ldir = _fields()
    rng = np.random.default_rng(1)
    sx = rng.normal(0, 0.1, (ROWS, COLS)).astype(np.float32)
    sy = rng.normal(0, 0.1, (ROWS, COLS)).astype(np.float32)
    d = log_shading_ratio(sx, sy, phi, ldir)[1]
    eps = np.float32(1e-3)
    fd = (
        log_shading_ratio(sx + eps, sy, phi, ldir)[0]
        - log_shading_ratio(sx - eps, sy, phi, ldir)[0]
    ) / (2 * eps)
    np.testing.assert_allclose(d, fd, rtol=2e-3, atol=2e-3)
    # The panel at 56°: ~ −tan 56° per unit x-slope on a flat patch.
    assert float(np.median(log_shading_ratio(sx * 0, sy * 0, phi, ldir)[1])) == pytest.approx(
        -np.tan(np.radians(56.0)), rel=0.05
    )


def test_panel_irradiance_on_the_coarse_grid_matches_the_closed_form_everywhere() -> None:
    grid = _grid()
    z = np.full((ROWS, COLS), 0.5, np.float32)
    phi = panel_irradiance_vectors(_panel_corners(), grid, z)
    xs, ys = grid.centres()
    for r, c in ((0, 0), (37, 101), (ROWS - 1, COLS - 1), (80, 5)):
        p = np.array([xs[c], ys[r], 0.5])
        exact = polygon_vector_irradiance((_panel_corners() - p)[None])[0]
        np.testing.assert_allclose(phi[r, c], exact, rtol=1e-4)


def test_fused_slope_recovers_relief_the_heights_smooth_away() -> None:
    z_um, tx, ty = _surface()
    z_smooth = smooth_height(z_um, sigma_px=10.0)  # the 0.25 mm smoothing: the ripple is gone
    gy, gx = (a.astype(np.float32) for a in np.gradient(z_smooth * 1e-3, PIXEL_MM))
    phi, ldir = _fields()
    g90, col = _frames(tx, ty, phi, ldir)
    args = (g90, col, gx, gy, phi, ldir, np.ones((ROWS, COLS), bool))
    # Noise-free frames, heights far worse than the ratio's floor: the ratio wins.
    fused = fused_slope_x(*args, gain_e_per_dn=1e6, calibration_sigma_px=10.0, height_sigma_rad=1.0)
    inner = np.s_[20:-20, 20:-20]  # the low-pass's reflected borders
    before, after = _rms_deg(gx[inner], tx[inner]), _rms_deg(fused[inner], tx[inner])
    print(f"x-slope error: heights {before:.2f} deg, fused {after:.2f} deg")
    assert before > 1.5  # the ripple: ±4.3° of slope, ±2.8° on the discrete gradient
    assert after < 0.15 * before
    # Heights as good as the ratio's floor, uniform albedo: the Wiener blend goes half way.
    g90, col = _frames(tx, ty, phi, ldir, albedo_contrast=0.0)
    args = (g90, col, gx, gy, phi, ldir, np.ones((ROWS, COLS), bool))
    fused = fused_slope_x(*args, gain_e_per_dn=1e6, calibration_sigma_px=10.0, height_sigma_rad=1.0)
    half = fused_slope_x(
        *args,
        gain_e_per_dn=1e6,
        calibration_sigma_px=10.0,
        height_sigma_rad=float(np.radians(RATIO_FLOOR_DEG)),
    )
    share = np.sum((half - gx)[inner] * (fused - gx)[inner]) / np.sum(((fused - gx)[inner]) ** 2)
    assert share == pytest.approx(0.5, abs=0.01)


def test_dark_unusable_and_noisy_pixels_keep_the_heights_slope() -> None:
    z_um, tx, ty = _surface()
    gy, gx = (
        a.astype(np.float32)
        for a in np.gradient(smooth_height(z_um, sigma_px=10.0) * 1e-3, PIXEL_MM)
    )
    phi, ldir = _fields()
    g90, col = _frames(tx, ty, phi, ldir)
    g90[:40, :] = MIN_SIGNAL_DN * 0.5  # too dark to use
    usable = np.ones((ROWS, COLS), bool)
    usable[:, :30] = False  # e.g. a shadow
    args = (g90, col, gx, gy, phi, ldir, usable)
    fused = fused_slope_x(*args, gain_e_per_dn=1e6, calibration_sigma_px=10.0, height_sigma_rad=0.1)
    np.testing.assert_array_equal(fused[:40], gx[:40])
    np.testing.assert_array_equal(fused[:, :30], gx[:, :30])
    # A ratio far noisier than the heights' error barely moves them (Wiener blend).
    noisy = fused_slope_x(
        *args, gain_e_per_dn=1e-6, calibration_sigma_px=10.0, height_sigma_rad=0.01
    )
    assert float(np.max(np.abs(noisy - gx))) < 1e-4
    none = fused_slope_x(*args, gain_e_per_dn=1e6, calibration_sigma_px=10.0, height_sigma_rad=0.0)
    np.testing.assert_array_equal(none, gx)


def test_a_misregistered_albedo_edge_makes_no_false_slope() -> None:
    gx, gy = _surface()[1:]  # the heights resolve the relief here: only the edge is tested
    phi, ldir = _fields()
    g90, col = _frames(gx, gy, phi, ldir, albedo_contrast=0.0)
    # A ×3 albedo step, seen one pixel apart by the two cameras (a height error's parallax).
    g90[:, 120:] *= 3.0
    col[:, 121:] *= 3.0
    fused = fused_slope_x(
        g90,
        col,
        gx,
        gy,
        phi,
        ldir,
        np.ones((ROWS, COLS), bool),
        gain_e_per_dn=1e6,
        calibration_sigma_px=10.0,
    )
    # The raw ratio reads ln 3 / 1.5 ≈ 36° of false slope in the step's column; the
    # blend keeps < 0.5° of it there, and the calibration's low-pass (σ 10 px) spreads
    # ~1/25 of it over the neighbouring columns (~1.3°).
    shift = np.degrees(np.abs(np.arctan(fused) - np.arctan(gx)))[20:-20, 100:140]
    print(f"largest slope change near the edge: {shift.max():.2f} deg")
    assert shift.max() < 2.0
    assert shift[:, 20].max() < 0.5  # the step's column


def test_brightest_channel_is_the_one_with_the_highest_median() -> None:
    s = np.array([[10.0, 300.0, 20.0], [12.0, 250.0, 900.0], [9.0, 280.0, 15.0]], np.float32)
    assert brightest_channel(s) == 1
