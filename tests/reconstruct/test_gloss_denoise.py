"""The gloss denoise (``gloss_denoise.py``): synthetic gloss maps with known answers, and a
SIMULATED 1/16 tile through ``reconstruct_tile`` with the denoise off and on."""

from __future__ import annotations

import math

import numpy as np
import pydantic
import pytest
from rig_scenes import Scene

from processing.reconstruct.evaluation import pearson, specular_peak_truth
from processing.reconstruct.gloss_denoise import (
    flat_noise_gain,
    fresnel_log_slope,
    lee_denoise,
    relative_noise,
    window_mean,
)
from processing.reconstruct.options import ProcessOptions
from processing.reconstruct.tile_pipeline import TileCalibration, TileProducts, reconstruct_tile
from processing.virtual_rig.optics import fresnel_rs_rp


def _noisy(
    shape: tuple[int, int], level: np.ndarray | float, sigma_rel: float, seed: int
) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return (level * (1.0 + sigma_rel * rng.standard_normal(shape))).astype(np.float32)


@pytest.mark.parametrize("sigma_px", [1.5, 4.0, 10.0])
def test_a_uniform_gloss_with_known_noise_comes_out_with_the_predicted_sigma(
    sigma_px: float,
) -> None:
    n = int(30 * sigma_px) + 60
    g = _noisy((n, n), 0.8, 0.12, seed=1)
    out = lee_denoise(g, np.ones(g.shape, bool), 0.12, sigma_px=sigma_px)
    m = int(4 * sigma_px) + 2  # away from the reflected borders
    inner = out[m:-m, m:-m]
    gain = float(np.std(inner)) / (0.8 * 0.12)
    assert gain == pytest.approx(flat_noise_gain(sigma_px), rel=0.15)
    assert gain < 0.5  # a real reduction, at least 2x
    assert float(np.mean(inner)) == pytest.approx(0.8, rel=0.005)  # unbiased


def test_the_per_pixel_noise_sets_the_reduction_where_it_holds() -> None:
    # Left half 4 % noise, right half 20 %, on one uniform gloss; each half is told its own σ.
    sigma_px, n = 4.0, 240
    level = 0.5
    rel = np.where(np.arange(n)[None, :] < n // 2, 0.04, 0.20).astype(np.float32)
    rel = np.broadcast_to(rel, (n, n))
    rng = np.random.default_rng(2)
    g = (level * (1.0 + rel * rng.standard_normal((n, n)))).astype(np.float32)
    out = lee_denoise(g, np.ones(g.shape, bool), rel, sigma_px=sigma_px)
    m = 20
    for cols, s in ((slice(m, n // 2 - m), 0.04), (slice(n // 2 + m, n - m), 0.20)):
        gain = float(np.std(out[m:-m, cols])) / (level * s)
        assert gain == pytest.approx(flat_noise_gain(sigma_px), rel=0.2)


def test_a_sharp_matte_gloss_edge_keeps_its_contrast_within_a_few_pixels() -> None:
    # Full-resolution scale (σ 10 px = 0.25 mm at 25 µm): a matte passage (0.15) beside a
    # glossy stroke (1.0), both with 15 % noise.
    rows, cols, edge, sigma_px = 120, 240, 120, 10.0
    truth = np.where(np.arange(cols)[None, :] < edge, 0.15, 1.0).astype(np.float32)
    truth = np.broadcast_to(truth, (rows, cols))
    g = _noisy((rows, cols), truth, 0.15, seed=3)
    out = lee_denoise(g, np.ones(g.shape, bool), 0.15, sigma_px=sigma_px)
    profile = out[20:-20].mean(axis=0)
    for d in (0, 3, 5, 10):  # px from the edge, each side
        matte, glossy = float(profile[edge - 1 - d]), float(profile[edge + d])
        assert matte == pytest.approx(0.15, rel=0.12 if d == 0 else 0.08)
        assert glossy == pytest.approx(1.0, rel=0.05)
        assert glossy / matte > 0.88 * (1.0 / 0.15)  # the contrast is kept
    # The plain window mean of the same σ smears it over tens of pixels.
    blur = window_mean(g, sigma_px)[20:-20].mean(axis=0)
    assert blur[edge - 1 - 5] > 0.15 * 2.0 and blur[edge + 5] < 1.0 * 0.8
    # Far from the edge the noise is gone as on a uniform patch.
    far = out[20:-20, 200:-20]
    assert float(np.std(far)) / 0.15 < 2.0 * flat_noise_gain(sigma_px)


def test_masked_and_nan_pixels_take_no_part_and_stay_as_they_were() -> None:
    n = 100
    g = _noisy((n, n), 0.6, 0.1, seed=4)
    usable = np.ones((n, n), bool)
    usable[40:60, 40:60] = False  # a masked square: its values are kept, never used
    g[10:15, 70:90] = np.nan  # not measured
    usable[10:15, 70:90] = False
    wild = g.copy()
    wild[40:60, 40:60] = 1e6
    a = lee_denoise(g, usable, 0.1, sigma_px=4.0)
    b = lee_denoise(wild, usable, 0.1, sigma_px=4.0)
    np.testing.assert_array_equal(a[usable], b[usable])  # masked values do not leak
    np.testing.assert_array_equal(a[40:60, 40:60], g[40:60, 40:60])
    np.testing.assert_array_equal(b[40:60, 40:60], wild[40:60, 40:60])
    assert np.isnan(a[10:15, 70:90]).all()
    assert np.isfinite(a[usable]).all()
    # A NaN pixel marked usable is still not used, and stays NaN.
    g2 = g.copy()
    g2[80, 20] = np.nan
    c = lee_denoise(g2, np.ones((n, n), bool), 0.1, sigma_px=4.0)
    assert np.isnan(c[80, 20]) and np.isfinite(c[79, 20])


def test_the_relative_noise_is_the_fresnel_slope_times_the_normals_uncertainty() -> None:
    theta = np.radians(np.array([[40.0, 56.0, 65.0]], np.float32))
    h = 1e-5
    rs1, rp1 = fresnel_rs_rp(theta.astype(np.float64) + h, 1.495)
    rs0, rp0 = fresnel_rs_rp(theta.astype(np.float64) - h, 1.495)
    numeric = (np.log(rs1 - rp1) - np.log(rs0 - rp0)) / (2 * h)
    np.testing.assert_allclose(fresnel_log_slope(theta, 1.495), np.abs(numeric), rtol=0.01)
    # ~4.7 % per degree of mirror angle at 56°.
    assert float(fresnel_log_slope(theta, 1.495)[0, 1]) * math.radians(1) == pytest.approx(
        0.047, abs=0.002
    )
    nu = np.radians(np.array([[0.0, 3.0, 1.0]], np.float32))
    unseen = math.radians(2.0)
    got = relative_noise(theta, nu, refractive_index=1.495, unseen_rad=unseen)
    want = fresnel_log_slope(theta, 1.495) * np.hypot(nu, unseen)
    np.testing.assert_allclose(got, want, rtol=1e-5)


def test_the_option_is_validated_and_none_turns_it_off() -> None:
    assert ProcessOptions().gloss_denoise_mm == 0.25
    assert ProcessOptions(gloss_denoise_mm=None).gloss_denoise_mm is None
    assert ProcessOptions(gloss_denoise_mm=0.1).gloss_denoise_mm == 0.1
    for bad in (0.0, -0.25, "wide"):
        with pytest.raises(pydantic.ValidationError, match="gloss_denoise_mm"):
            ProcessOptions(gloss_denoise_mm=bad)  # type: ignore[arg-type]
    with pytest.raises(pydantic.ValidationError, match="gloss_denoise"):
        ProcessOptions(gloss_denoise=0.25)  # type: ignore[call-arg]  # unknown key refused


def _tile(scene: Scene, **options: object) -> TileProducts:
    return reconstruct_tile(
        scene.frame,
        tile_id="r00_c00",
        fringes=scene.fringes,
        polarizer_angles=(0.0, 90.0),
        stage_mm=(0.0, 0.0),
        calibration=TileCalibration(scene.geometry, scene.sensor, None, "as-built rig"),
        options=ProcessOptions(**options),  # type: ignore[arg-type]
    )


def test_off_is_the_per_pixel_gloss_and_on_raises_r_keeping_it(sunflowers_noisy: Scene) -> None:
    off = _tile(sunflowers_noisy, gloss_denoise_mm=None)
    on = _tile(sunflowers_noisy)
    # Off: the uninfilled map is the per-pixel one itself; on: the per-pixel map is off's,
    # byte for byte, and the masks do not move.
    assert off.gloss_uninfilled is off.gloss_per_pixel
    assert on.gloss_per_pixel.tobytes() == off.gloss_uninfilled.tobytes()
    np.testing.assert_array_equal(on.mask_infilled, off.mask_infilled)
    np.testing.assert_array_equal(on.mask_normal, off.mask_normal)
    np.testing.assert_array_equal(
        np.isfinite(on.gloss_uninfilled), np.isfinite(off.gloss_uninfilled)
    )
    h = on.height
    peak = specular_peak_truth(sunflowers_noisy.truth, sunflowers_noisy.rig, h.grid)
    use = ~(on.mask_normal | on.mask_shadow) & h.valid & np.isfinite(on.gloss_uninfilled)
    r_off = pearson(off.gloss_uninfilled, peak, use)
    r_on = pearson(on.gloss_uninfilled, peak, use)
    print(f"1/16 sunflowers, noise on: gloss r {r_off:.4f} -> {r_on:.4f} on {use.mean():.1%}")
    assert r_on > r_off + 0.002
