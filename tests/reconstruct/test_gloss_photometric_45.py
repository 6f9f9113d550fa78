"""The diffuse part of 0°/45°/90° gloss frames (unpolarised_part): known answers."""

from __future__ import annotations

import numpy as np
import pytest

from processing.reconstruct.height_grid import GridSpec
from processing.reconstruct.masks import smooth_height
from processing.reconstruct.photometric_normals import (
    fused_slope_x,
    light_directions,
    panel_irradiance_vectors,
    unpolarised_part,
)

#: The rig's analyser (TileGeometry defaults).
K1, K2 = 0.88, 0.0022
PIXEL_MM = 0.025
ROWS, COLS = 120, 200


def _frames(d: np.ndarray, s: np.ndarray, phi_rad: np.ndarray) -> dict[float, np.ndarray]:
    """Malus with extinction, as the virtual rig renders: polarised specular S at φ."""
    out = {}
    for a in (0.0, 45.0, 90.0):
        c2 = np.cos(np.radians(a) - phi_rad) ** 2
        out[a] = (d * 0.5 * (K1 + K2) + s * (K1 * c2 + K2 * (1.0 - c2))).astype(np.float32)
    return out


def test_the_diffuse_is_recovered_for_any_specular_angle() -> None:
    rng = np.random.default_rng(4)
    shape = (50, 60)
    d = rng.uniform(20.0, 400.0, shape)
    s = rng.uniform(0.0, 3000.0, shape)  # up to ~8× the diffuse
    phi = rng.uniform(-np.pi / 2, np.pi / 2, shape)
    f = _frames(d, s, phi)
    diffuse, var = unpolarised_part(f[0.0], f[45.0], f[90.0], k1=K1, k2=K2, gain_e_per_dn=1.0)
    expected = d * 0.5 * (K1 + K2)  # the diffuse as the 90° frame holds it
    np.testing.assert_allclose(diffuse, expected, rtol=1e-3, atol=0.05)
    # The 90° frame alone keeps the specular wherever φ is not exactly 0.
    assert float(np.max(np.abs(f[90.0] - expected) / expected)) > 1.0
    assert diffuse.dtype == np.float32 and var.dtype == np.float32
    with pytest.raises(ValueError, match="k1 > k2"):
        unpolarised_part(f[0.0], f[45.0], f[90.0], k1=K2, k2=K1, gain_e_per_dn=1.0)


def test_the_variance_is_the_shot_noise_of_the_three_frames() -> None:
    rng = np.random.default_rng(5)
    n = 40000
    gain = 2.0  # e⁻ per DN
    d = np.full(n, 300.0)
    s = np.full(n, 1500.0)
    phi = np.full(n, np.radians(7.0))
    f = _frames(d, s, phi)
    noisy = {a: (rng.poisson(v * gain) / gain).astype(np.float32) for a, v in f.items()}
    diffuse, var = unpolarised_part(
        noisy[0.0], noisy[45.0], noisy[90.0], k1=K1, k2=K2, gain_e_per_dn=gain
    )
    empirical = float(np.var(diffuse))
    predicted = float(np.mean(var))
    print(f"diffuse variance: predicted {predicted:.1f} DN², Monte Carlo {empirical:.1f} DN²")
    assert predicted == pytest.approx(empirical, rel=0.05)
    assert float(np.mean(diffuse)) == pytest.approx(300.0 * 0.5 * (K1 + K2), rel=0.01)


def _panel_corners() -> np.ndarray:
    centre = np.array([370.0, 0.0, 247.0])  # ~445 mm away at 56° towards +x
    n = -centre / np.linalg.norm(centre)
    u = np.array([0.0, 1.0, 0.0])
    v = np.cross(n, u)
    return np.array(
        [centre + a * 140.0 * u + b * 140.0 * v for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    )


def test_the_shading_ratio_of_the_diffuse_part_has_no_specular_leak() -> None:
    grid = GridSpec(origin_x_mm=-2.5, origin_y_mm=-1.5, pixel_mm=PIXEL_MM, rows=ROWS, cols=COLS)
    x, y = np.meshgrid((np.arange(COLS) + 0.5) * PIXEL_MM, (np.arange(ROWS) + 0.5) * PIXEL_MM)
    z_um = (1.2 * np.sin(2 * np.pi * x / 0.1) + 30.0 * np.exp(-(((x - 2.5) / 1.2) ** 2))).astype(
        np.float32
    )
    ty, tx = (a.astype(np.float32) for a in np.gradient(z_um * 1e-3, PIXEL_MM))
    gy, gx = (
        a.astype(np.float32)
        for a in np.gradient(smooth_height(z_um, sigma_px=10.0) * 1e-3, PIXEL_MM)
    )
    z0 = np.zeros((ROWS, COLS), np.float32)
    phi_e = panel_irradiance_vectors(_panel_corners(), grid, z0)
    ldir = light_directions(np.array([0.0, 0.0, 500.0]), grid, z0)
    inv = 1.0 / np.sqrt(tx * tx + ty * ty + 1.0)
    nrm = np.stack([-tx * inv, -ty * inv, inv], axis=-1)
    albedo = 0.1 + 0.05 * np.sin(3 * x) * np.cos(2 * y)
    diffuse_lit = 3000.0 * albedo * np.einsum("ijk,ijk->ij", nrm, phi_e) / (0.5 * (K1 + K2))
    col = (4000.0 * albedo * np.einsum("ijk,ijk->ij", nrm, ldir)).astype(np.float32)
    # A glossy dark paint: specular 10× the diffuse, its s axis turned per pixel by the relief.
    rng = np.random.default_rng(6)
    spec = 10.0 * diffuse_lit * rng.uniform(0.5, 1.5, (ROWS, COLS))
    s_angle = np.radians(rng.normal(0.0, 4.0, (ROWS, COLS)))
    f = _frames(diffuse_lit, spec, s_angle)
    d, var = unpolarised_part(f[0.0], f[45.0], f[90.0], k1=K1, k2=K2, gain_e_per_dn=1e6)
    usable = np.ones((ROWS, COLS), bool)

    def fused(g: np.ndarray, var_dn2: np.ndarray | None) -> np.ndarray:
        return fused_slope_x(
            g,
            col,
            gx,
            gy,
            phi_e,
            ldir,
            usable,
            gain_e_per_dn=1e6,
            calibration_sigma_px=10.0,
            height_sigma_rad=1.0,
            gloss_var_dn2=var_dn2,
        )

    from_90, from_d = fused(f[90.0], None), fused(d, var)

    def rms_deg(a: np.ndarray) -> float:
        e = np.arctan(a[15:-15, 15:-15]) - np.arctan(tx[15:-15, 15:-15])
        return float(np.degrees(np.sqrt(np.mean(e * e))))

    heights, e90, ed = rms_deg(gx), rms_deg(from_90), rms_deg(from_d)
    print(f"x-slope error: heights {heights:.2f}, 90° frame {e90:.2f}, diffuse part {ed:.2f} deg")
    assert ed < 0.2 * heights  # the ripple is recovered
    assert ed < 0.3 * e90  # the 90° frame's leak is not


def test_a_clipped_sample_gives_no_diffuse_and_keeps_the_heights_slope() -> None:
    # A glint that clips the 0° frame: its sample reads low, so the amplitude and D come out
    # wrong (negative here); marked clipped (at saturation, or NaN: a clipped camera
    # pixel in the sample's footprint) it gives NaN, and the blend keeps the heights' slope.
    clip_dn = 3000.0
    d = np.full((3, 4), 200.0)
    s = np.tile([500.0, 6000.0, 6000.0, 500.0], (3, 1))  # the two middle glints clip 0°
    f = _frames(d, s, np.zeros_like(d))
    f = {a: np.minimum(v, np.float32(clip_dn)) for a, v in f.items()}
    f[0.0][:, 2] = np.nan  # sampled next to a clipped camera pixel
    f[0.0][:, 3] = np.nan  # idem, though the value would have been fine
    wrong, _ = unpolarised_part(f[0.0], f[45.0], f[90.0], k1=K1, k2=K2, gain_e_per_dn=1.0)
    true_d = 200.0 * 0.5 * (K1 + K2)
    assert abs(float(wrong[0, 1]) - true_d) > 2.0 * true_d  # unchecked: a false D
    diffuse, var = unpolarised_part(
        f[0.0], f[45.0], f[90.0], k1=K1, k2=K2, gain_e_per_dn=1.0, clip_dn=clip_dn
    )
    np.testing.assert_allclose(diffuse[:, 0], true_d, rtol=1e-3)
    assert np.isnan(diffuse[:, 1:]).all() and np.isnan(var[:, 1:]).all()
    assert np.isfinite(var[:, 0]).all()
    # In the blend a NaN diffuse keeps the heights' slope.
    slope = np.full(d.shape, 0.05, np.float32)
    phi_e = np.broadcast_to(np.array([0.6, 0.0, 0.5], np.float32), (*d.shape, 3)).copy()
    ldir = np.broadcast_to(np.array([0.0, 0.0, 1.0], np.float32), (*d.shape, 3)).copy()
    col = np.full(d.shape, 400.0, np.float32)
    fused = fused_slope_x(
        diffuse,
        col,
        slope,
        np.zeros_like(slope),
        phi_e,
        ldir,
        np.ones(d.shape, bool),
        gain_e_per_dn=1.0,
        calibration_sigma_px=1.0,
        gloss_var_dn2=var,
    )
    np.testing.assert_array_equal(fused[:, 1:], slope[:, 1:])
