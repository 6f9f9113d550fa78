"""Blue-noise halftoning keeps the mean coverage and has no low-frequency structure."""

from __future__ import annotations

import numpy as np
import pytest

from processing.export.halftone import (
    blue_noise_mask,
    dither_coverage,
    gloss_layer_offsets,
    matte_coverage,
)


@pytest.mark.parametrize("level", [0.0, 0.01, 0.1, 0.33, 0.5, 0.77, 0.99, 1.0])
def test_constant_coverage_is_kept_within_one_percent(level: float) -> None:
    mask = blue_noise_mask(64)
    dots = dither_coverage(np.full((500, 700), level), mask=mask)
    assert abs(dots.mean() - level) <= 0.01


def test_gradient_coverage_is_kept_within_one_percent_in_every_block() -> None:
    mask = blue_noise_mask(64)
    coverage = np.tile(np.linspace(0.0, 1.0, 1024), (512, 1))
    dots = dither_coverage(coverage, mask=mask)
    for r in range(0, 512, 64):
        for c in range(0, 1024, 64):
            want = coverage[r : r + 64, c : c + 64].mean()
            got = dots[r : r + 64, c : c + 64].mean()
            assert abs(got - want) <= 0.01, (r, c, want, got)


def test_mask_uses_every_threshold_once() -> None:
    mask = blue_noise_mask(64)
    assert np.unique(mask).size == mask.size
    assert mask.min() > 0.0 and mask.max() < 1.0


def test_mask_is_blue_noise_with_less_low_frequency_energy_than_white_noise() -> None:
    mask = blue_noise_mask(64).astype(np.float64)
    white = np.random.default_rng(1).random((64, 64))

    def low_fraction(a: np.ndarray) -> float:
        spectrum = np.abs(np.fft.fft2(a - a.mean())) ** 2
        f = np.fft.fftfreq(64)
        radius = np.hypot(*np.meshgrid(f, f, indexing="ij"))
        return float(spectrum[radius < 0.1].sum() / spectrum.sum())

    assert low_fraction(mask) < 0.1 * low_fraction(white)


def test_strips_line_up_with_the_whole_page() -> None:
    mask = blue_noise_mask(64)
    coverage = np.random.default_rng(3).random((300, 200))
    whole = dither_coverage(coverage, mask=mask, offset=(5, 9))
    strips = np.vstack(
        [
            dither_coverage(coverage[r : r + 70], mask=mask, row0=r, offset=(5, 9))
            for r in range(0, 300, 70)
        ]
    )
    np.testing.assert_array_equal(whole, strips)


def test_shifted_layers_do_not_stack_their_dots() -> None:
    mask = blue_noise_mask(64)
    offsets = gloss_layer_offsets(6, 64)
    assert len(set(offsets)) == 6
    a = dither_coverage(np.full((256, 256), 0.5), mask=mask, offset=offsets[1])
    b = dither_coverage(np.full((256, 256), 0.5), mask=mask, offset=offsets[2])
    overlap = float((a & b).mean())
    assert 0.15 < overlap < 0.35  # independent layers overlap ~25 %, identical ones 50 %


def test_matte_areas_get_the_most_coverage() -> None:
    np.testing.assert_allclose(matte_coverage(np.array([0.0, 25.0, 100.0])), [1.0, 0.75, 0.0])
