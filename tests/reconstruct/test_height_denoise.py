"""The height map's edge-preserving, inverse-variance weighted 3 × 3 denoise (smoothing.py)."""

from __future__ import annotations

import cv2
import numpy as np

from processing.reconstruct.smoothing import denoise_height


def _grid_noise(rows: int, cols: int, sigma_cam: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Independent camera-pixel noise resampled bilinearly at 1.025 px per cell, as the grid is."""
    rng = np.random.default_rng(seed)
    shape = (int(rows * 1.03) + 4, int(cols * 1.03) + 4)
    cam = rng.normal(0.0, sigma_cam, shape).astype(np.float32)
    u, v = np.meshgrid(np.arange(cols) * 1.025 + 0.3, np.arange(rows) * 1.025 + 0.3)
    noise = cv2.remap(cam, u.astype(np.float32), v.astype(np.float32), cv2.INTER_LINEAR)
    fu, fv = u - np.floor(u), v - np.floor(v)
    vfac = ((1 - fu) ** 2 + fu**2) * ((1 - fv) ** 2 + fv**2)
    return noise, (sigma_cam * np.sqrt(vfac)).astype(np.float32)


def test_denoise_reduces_noise_and_predicts_its_sigma() -> None:
    rows, cols = 400, 600
    noise, sigma = _grid_noise(rows, cols, 30.0, seed=1)
    slope = (np.arange(cols, dtype=np.float32) * 5.0)[None, :].repeat(rows, 0)  # 5 µm per cell
    valid = np.ones((rows, cols), bool)
    z, s = denoise_height(slope + noise, sigma, valid, sigma_px=1.0)
    inner = (slice(2, -2), slice(2, -2))
    measured = float(np.std((z - slope)[inner]))
    predicted = float(np.sqrt(np.mean(s[inner] ** 2)))
    before = float(np.std(noise[inner]))
    print(f"noise {before:.2f} -> {measured:.2f} um, predicted {predicted:.2f} um")
    assert measured < 0.5 * before
    assert 0.85 < measured / predicted < 1.15
    assert abs(float(np.mean((z - slope)[inner]))) < 0.2  # a linear slope is not biased


def test_denoise_never_smooths_across_a_cliff() -> None:
    rows, cols = 100, 100
    noise, sigma = _grid_noise(rows, cols, 10.0, seed=2)
    truth = np.zeros((rows, cols), np.float32)
    truth[:, 50:] = 1000.0  # a 1 mm cliff
    valid = np.ones((rows, cols), bool)
    z, s = denoise_height(truth + noise, sigma, valid, sigma_px=1.0)
    edge = (slice(2, -2), slice(48, 52))
    err = np.abs(z - truth)[edge]
    print(f"next to the cliff: max error {err.max():.1f} um (sigma out {float(s[edge].max()):.1f})")
    assert err.max() < 6.0 * float(s[edge].max())
    assert err.max() < 60.0


def test_invalid_pixels_are_neither_used_nor_changed() -> None:
    rows, cols = 50, 50
    noise, sigma = _grid_noise(rows, cols, 10.0, seed=3)
    valid = np.ones((rows, cols), bool)
    valid[20:25, 20:25] = False
    z_in = noise.copy()
    z_in[~valid] = 5000.0  # a hole's fill value must not leak into its neighbours
    z, s = denoise_height(z_in, sigma, valid, sigma_px=1.0)
    assert (z[~valid] == 5000.0).all()
    assert np.abs(z[valid]).max() < 60.0
    assert np.isfinite(s[valid]).all()
