"""The height denoise: its noise model after phase smoothing, its σ threshold, its pipeline call."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from rig_scenes import Scene

from processing.reconstruct.evaluation import height_errors, height_truth_on_grid
from processing.reconstruct.height import reconstruct_height
from processing.reconstruct.smoothing import (
    denoise_height,
    grid_neighbour_correlation,
    smooth_weighted,
)
from processing.reconstruct.tile_pipeline import ProcessOptions, denoised_height

INNER = (slice(10, -10), slice(10, -10))


def _grid_noise(
    rows: int, cols: int, sigma_cam: float, smoothing_px: float, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """Camera-pixel noise, phase-smoothed as the pipeline does, resampled at 1.025 px per cell."""
    rng = np.random.default_rng(seed)
    shape = (int(rows * 1.03) + 20, int(cols * 1.03) + 20)
    cam = rng.normal(0.0, sigma_cam, shape).astype(np.float32)
    cam, s_cam = smooth_weighted(cam, np.full(shape, sigma_cam, np.float32), sigma_px=smoothing_px)
    u, v = np.meshgrid(np.arange(cols) * 1.025 + 5.3, np.arange(rows) * 1.025 + 5.3)
    noise = cv2.remap(cam, u.astype(np.float32), v.astype(np.float32), cv2.INTER_LINEAR)
    rho = float(np.exp(-1.0 / (4.0 * smoothing_px**2))) if smoothing_px > 0 else 0.0
    fu, fv = u - np.floor(u), v - np.floor(v)
    vfac = (1 - 2 * fu * (1 - fu) * (1 - rho)) * (1 - 2 * fv * (1 - fv) * (1 - rho))
    sigma = float(np.median(s_cam)) * np.sqrt(vfac)
    return noise, sigma.astype(np.float32)


def _neighbour_correlation(a: np.ndarray) -> float:
    a = a[INNER] - a[INNER].mean()
    return float(np.mean(a[:, 1:] * a[:, :-1]) / np.var(a))


@pytest.mark.parametrize("smoothing_px", [0.0, 1.0, 1.5])
def test_neighbour_correlation_follows_the_phase_smoothing(smoothing_px: float) -> None:
    noise, _ = _grid_noise(300, 400, 30.0, smoothing_px, seed=4)
    measured = _neighbour_correlation(noise)
    model = grid_neighbour_correlation(smoothing_px)
    print(f"phase smoothing {smoothing_px} px: correlation {measured:.3f}, model {model:.3f}")
    assert abs(measured - model) < 0.05


def test_denoise_sigma_holds_on_phase_smoothed_noise() -> None:
    # With the default 1.5 px phase smoothing, neighbours are 0.9 correlated: the 3 × 3
    # mean removes little, and its σ must say so (the bilinear-only 0.25 was 1.9× optimistic).
    noise, sigma = _grid_noise(300, 400, 30.0, 1.5, seed=5)
    valid = np.ones(noise.shape, bool)
    rho = grid_neighbour_correlation(1.5)
    z, s = denoise_height(noise, sigma, valid, sigma_px=1.0, neighbour_correlation=rho)
    measured = float(np.std(z[INNER]))
    predicted = float(np.sqrt(np.mean(s[INNER] ** 2)))
    print(f"noise {np.std(noise[INNER]):.2f} -> {measured:.2f} um, predicted {predicted:.2f}")
    assert measured < np.std(noise[INNER])
    assert 0.9 < measured / predicted < 1.2


def test_pixels_below_the_threshold_keep_their_value_and_sigma() -> None:
    noise, sigma = _grid_noise(200, 200, 30.0, 0.0, seed=6)
    sigma = sigma.copy()
    sigma[:, :100] *= 0.1  # the left half well measured (σ ≈ 2 µm), the right half not
    noise = noise.copy()
    noise[:, :100] *= 0.1
    valid = np.ones(noise.shape, bool)
    z, s = denoise_height(noise, sigma, valid, sigma_px=1.0, above_um=10.0)
    keep = sigma <= 10.0
    assert keep[:, :100].all() and not keep[:, 100:].any()
    assert np.array_equal(z[keep], noise[keep])
    assert np.array_equal(s[keep], sigma[keep])
    right = (slice(10, -10), slice(110, -10))
    print(f"right half: {np.std(noise[right]):.2f} -> {np.std(z[right]):.2f} um")
    assert np.std(z[right]) < 0.6 * np.std(noise[right])


def test_pipeline_denoise_lowers_the_rmse_and_keeps_well_measured_pixels(
    sunflowers_noisy: Scene,
) -> None:
    scene = sunflowers_noisy
    grid = scene.grid()
    smoothing_px = ProcessOptions().phase_smoothing_full_px * scene.rig.preset.scale
    raw = reconstruct_height(
        scene.frame,
        scene.fringes,
        scene.geometry,
        grid,
        sensor=scene.sensor,
        smoothing_px=smoothing_px,
    )
    above = ProcessOptions().height_denoise_above_um
    assert above == 10.0  # on by default, for the pixels worse than the quality's 10 µm
    den = denoised_height(raw, above, smoothing_px)
    truth = height_truth_on_grid(scene.truth, scene.rig, grid)
    good = raw.valid & (raw.sigma_um <= above)
    noisy = raw.valid & (raw.sigma_um > above)  # (a valid pixel may lack a σ: left alone)
    before = height_errors(raw.z_um, truth, raw.valid, grid).rmse_um
    after = height_errors(den.z_um, truth, den.valid, grid).rmse_um
    # Measured where it acts: since the 1/16 sensor keeps quarter DN, only 13 % of the
    # pixels have σ > 10 µm (19 % before) and the whole-tile gain is diluted (8.2 -> 6.8).
    before_n = height_errors(raw.z_um, truth, noisy, grid).rmse_um
    after_n = height_errors(den.z_um, truth, noisy, grid).rmse_um
    print(
        f"1/16 noisy: RMSE every valid pixel {before:.1f} -> {after:.1f} um, "
        f"the denoised ones {before_n:.1f} -> {after_n:.1f} um"
    )
    assert after < before
    assert after_n < 0.75 * before_n
    assert np.array_equal(den.z_um[good], raw.z_um[good])
    assert np.array_equal(den.quality[good], raw.quality[good])
    # Never worse; equal only where the cliff test leaves a pixel no neighbour.
    assert (den.sigma_um[noisy] <= raw.sigma_um[noisy] * 1.0001).all()
    assert (den.sigma_um[noisy] < raw.sigma_um[noisy]).mean() > 0.95
    assert (den.quality[noisy] >= raw.quality[noisy]).all()
