"""The relief generator: deterministic, in range, with a canvas weave of the stated period."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from processing.synthetic.fields import Grid
from processing.synthetic.relief import (
    ReliefParams,
    WeaveParams,
    canvas_weave,
    cast_shadow_mask,
    generate_relief,
    slope_fraction,
)


@pytest.fixture(scope="module")
def sunflowers_patch() -> np.ndarray:
    return generate_relief(
        60.0, 40.0, pixel_mm=0.1, params=ReliefParams.sunflowers(), seed=7
    ).height_um


def test_same_seed_same_relief_other_seed_other_relief(sunflowers_patch: np.ndarray) -> None:
    again = generate_relief(60.0, 40.0, pixel_mm=0.1, params=ReliefParams.sunflowers(), seed=7)
    other = generate_relief(60.0, 40.0, pixel_mm=0.1, params=ReliefParams.sunflowers(), seed=8)
    assert np.array_equal(again.height_um, sunflowers_patch)
    assert not np.allclose(other.height_um, sunflowers_patch)


def test_relief_stays_within_1_1_mm_and_above_the_canvas(sunflowers_patch: np.ndarray) -> None:
    assert sunflowers_patch.shape == (400, 600)
    assert sunflowers_patch.min() >= 0.0
    assert sunflowers_patch.max() <= 1100.0
    # impasto, not a flat film: strokes stand several hundred micrometres proud
    assert np.percentile(sunflowers_patch, 99) > 300.0


def test_sunflowers_relief_is_mostly_painted_with_overlapping_strokes() -> None:
    r = generate_relief(80.0, 60.0, pixel_mm=0.2, params=ReliefParams.sunflowers(), seed=3)
    painted = r.paint_um > 5.0
    assert painted.mean() > 0.6
    assert len(np.unique(r.stroke_id)) > 50


def test_strokes_are_elongated_and_ridged() -> None:
    """One stroke alone: longer than wide, with bristle ridges across it."""
    one = replace(
        ReliefParams(),
        strokes=replace(ReliefParams().strokes, per_cm2=1.0 / 16.0),
        weave=WeaveParams(amplitude_um=0.0),
        ground_variation_um=0.0,
    )
    r = generate_relief(40.0, 40.0, pixel_mm=0.04, params=one, seed=11)
    assert r.n_strokes == 1
    sid = r.stroke_id
    k = int(np.bincount(sid.ravel())[1:].argmax()) + 1
    rows, cols = np.nonzero(sid == k)
    pts = np.stack([cols, rows], axis=1).astype(float)
    evals = np.linalg.eigvalsh(np.cov(pts.T))
    assert evals[1] / evals[0] > 3.0  # elongated
    # across the stroke the height has several local maxima (bristle ridges)
    centre_r, centre_c = int(rows.mean()), int(cols.mean())
    vec = np.linalg.eigh(np.cov(pts.T))[1][:, 0]  # short axis (x, y)
    t = np.arange(-400, 401)
    cc = np.clip((centre_c + t * vec[0]).astype(int), 0, sid.shape[1] - 1)
    rr = np.clip((centre_r + t * vec[1]).astype(int), 0, sid.shape[0] - 1)
    profile = r.paint_um[rr, cc]
    inside = profile > 1.0
    p = profile[inside]
    peaks = np.sum((p[1:-1] > p[:-2]) & (p[1:-1] > p[2:]))
    assert peaks >= 2


@pytest.mark.parametrize("pitch", [0.4, 0.6])
def test_weave_period_and_amplitude_match_parameters(pitch: float) -> None:
    grid = Grid.for_size(24.0, 24.0, 0.025)
    params = WeaveParams(thread_pitch_mm=pitch, amplitude_um=35.0, wobble_mm=0.0)
    w = canvas_weave(grid, params, rng=np.random.default_rng(0))
    assert 30.0 < float(w.max() - w.min()) <= 35.0  # 20-50 um peak to peak
    spectrum = np.abs(np.fft.rfft(w.mean(axis=0) * 0 + w[grid.rows // 3]))
    freqs = np.fft.rfftfreq(grid.cols, d=grid.pixel_mm)
    peak = freqs[1:][np.argmax(spectrum[1:])]
    assert peak == pytest.approx(1.0 / (2.0 * pitch), rel=0.05)


def test_weave_finer_than_nyquist_is_averaged_out_not_aliased() -> None:
    grid = Grid.for_size(20.0, 20.0, 0.4)  # 1/16-preset pixels: 0.8 mm < 2 px
    w = canvas_weave(grid, WeaveParams(thread_pitch_mm=0.4), rng=np.random.default_rng(0))
    assert np.all(w == 0.0)


def test_same_painting_at_two_pixel_sizes_agrees_when_block_averaged() -> None:
    fine = generate_relief(40.0, 30.0, pixel_mm=0.05, params=ReliefParams.moderate(), seed=5)
    coarse = generate_relief(40.0, 30.0, pixel_mm=0.2, params=ReliefParams.moderate(), seed=5)
    block = fine.height_um.reshape(150, 4, 200, 4).mean(axis=(1, 3))
    corr = np.corrcoef(block.ravel(), coarse.height_um.ravel())[0, 1]
    assert corr > 0.9


def test_sunflowers_slope_fraction_is_like_the_papers_normal_mask() -> None:
    """The paper's Sunflowers: 13.3 % of the surface tilts > 10 deg; ours is in the same range."""
    r = generate_relief(150.0, 150.0, pixel_mm=0.2, params=ReliefParams.sunflowers(), seed=1)
    frac = slope_fraction(r.height_um, pixel_mm=0.2, threshold_deg=10.0)
    assert 0.07 < frac < 0.2
    shadow = cast_shadow_mask(r.height_um, pixel_mm=0.2, incidence_deg=56.3).mean()
    assert 0.0005 < shadow < 0.01  # paper: 0.4 %


@pytest.mark.parametrize("incidence", [30.0, 56.3, 70.0])
def test_cast_shadow_of_a_block_has_the_closed_form_length(incidence: float) -> None:
    """A 0.5 mm block lit from +x shadows 0.5 tan(incidence) mm on its far (-x) side."""
    pixel = 0.01
    h = np.zeros((3, 1000))
    h[:, 600:700] = 500.0  # um
    mask = cast_shadow_mask(h, pixel_mm=pixel, incidence_deg=incidence)
    expected_px = 0.5 * np.tan(np.radians(incidence)) / pixel
    assert not mask[:, 600:].any()  # nothing on the lit side or on top
    assert abs(mask[1].sum() - expected_px) <= 1.0
    assert mask[1, 599] and not mask[1, 600 - int(np.ceil(expected_px)) - 1]
    flipped = cast_shadow_mask(h, pixel_mm=pixel, incidence_deg=incidence, from_plus_x=False)
    assert abs(flipped[1].sum() - expected_px) <= 1.0 and flipped[1, 700]
