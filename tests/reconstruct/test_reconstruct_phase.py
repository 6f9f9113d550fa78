"""Wrapped phase, its noise and validity, and the two unwrapping methods, on synthetic fringes."""

from __future__ import annotations

from functools import partial

import numpy as np
import pytest

from processing.reconstruct.errors import FrameInputError
from processing.reconstruct.phase import wrapped_phase
from processing.reconstruct.unwrap import fix_fringe_order, spatial_unwrap, temporal_unwrap

BLACK = 600.0
GAIN = 2.75
#: The D800E's constants (the tests' synthetic frames are 14-bit DN).
PHASE = partial(
    wrapped_phase, black_level_dn=BLACK, saturation_dn=16383, gain_e_per_dn=GAIN, read_noise_e=3.0
)


def fringe_frames(
    coord: np.ndarray,
    period: float,
    n: int,
    a_dn: float,
    b_dn: float,
    rng: np.random.Generator | None = None,
) -> list[np.ndarray]:
    """N raw frames ``black + A + B cos(2π x / p + 2π k / N)``, optionally with noise."""
    out = []
    for k in range(n):
        mean = a_dn + b_dn * np.cos(2 * np.pi * coord / period + 2 * np.pi * k / n)
        if rng is not None:
            e = rng.poisson(np.maximum(mean, 0) * GAIN) + rng.normal(0, 3.0, mean.shape)
            mean = e / GAIN
        out.append(np.clip(np.round(mean + BLACK), 0, 16383).astype(np.uint16))
    return out


@pytest.mark.parametrize("n", [3, 4, 6])
def test_wrapped_phase_recovers_the_projected_phase(n: int) -> None:
    x = np.linspace(0, 64, 256, dtype=np.float64)[None, :].repeat(8, 0)
    w = PHASE(fringe_frames(x, 16.0, n, 3000.0, 2500.0))
    truth = np.angle(np.exp(1j * 2 * np.pi * x / 16.0))
    err = np.angle(np.exp(1j * (w.phase - truth)))
    assert np.abs(err).max() < 2e-3
    assert np.allclose(w.modulation_dn, 2500.0, rtol=2e-3)
    assert np.allclose(w.offset_dn, 3000.0, rtol=1e-3)
    assert w.valid.all()


def test_phase_sigma_predicts_the_scatter_of_noisy_phase() -> None:
    rng = np.random.default_rng(0)
    x = np.full((200, 200), 5.3)
    w = PHASE(fringe_frames(x, 16.0, 6, 400.0, 300.0, rng))
    measured = float(np.std(w.phase))
    predicted = float(np.median(w.sigma_rad))
    assert 0.85 < measured / predicted < 1.15


def test_validity_rejects_low_modulation_and_saturation() -> None:
    x = np.linspace(0, 32, 64)[None, :].repeat(3, 0)
    frames = fringe_frames(x, 16.0, 6, 3000.0, 2500.0)
    frames[0][0, :10] = 16383  # saturated in one frame
    flat = fringe_frames(x, 16.0, 6, 3000.0, 1.0)  # no fringes: washed out
    w = PHASE(frames)
    assert not w.valid[0, :10].any() and w.valid[1:].all()
    assert not PHASE(flat).valid.any()


def test_frames_of_different_size_are_refused() -> None:
    a = np.zeros((4, 4), np.uint16)
    with pytest.raises(FrameInputError, match="frame 2"):
        PHASE([a, a, np.zeros((4, 5), np.uint16)])


def test_temporal_unwrapping_is_exact_where_the_coarse_phase_is_good() -> None:
    x = np.linspace(40.0, 760.0, 5000)[None, :]
    phases = [np.angle(np.exp(1j * 2 * np.pi * x / p)).astype(np.float32) for p in (800, 100, 16)]
    coord = temporal_unwrap(phases, (800.0, 100.0, 16.0), np.ones(x.shape, bool))
    assert np.abs(coord - x).max() < 1e-3


def test_spatial_unwrapping_with_matches_fixes_the_fringe_order_of_each_camera() -> None:
    rows, cols = 60, 400
    u = np.arange(cols, dtype=np.float64)[None, :].repeat(rows, 0)
    coord_l = 100.0 + 0.8 * u  # projector px seen by the left camera
    coord_r = 90.0 + 0.8 * u  # the right camera sees the same pattern 12.5 px further left
    valid = np.ones((rows, cols), bool)
    valid[:, 200:204] = False  # a gap: two regions, unwrapped independently
    wl = np.angle(np.exp(1j * 2 * np.pi * coord_l / 16.0)).astype(np.float32)
    wr = np.angle(np.exp(1j * 2 * np.pi * coord_r / 16.0)).astype(np.float32)
    ul, ll = spatial_unwrap(wl, valid)
    ur, lr = spatial_unwrap(wr, np.ones_like(valid))
    assert len(np.unique(ll[ll > 0])) == 2
    # Sparse matches: left pixel (u, v) sees what right pixel (u + 12.5, v) sees.
    lp = np.array([[u0, 30.0] for u0 in range(10, 380, 20)])
    rp = lp + np.array([12.5, 0.0])
    cl, cr = fix_fringe_order(ul, ll, ur, lr, lp, rp, period_px=16.0)
    ok = np.isfinite(cl)
    assert ok.sum() > 0.95 * rows * cols
    # Same projector coordinate at matching pixels, up to one common multiple of the period.
    d = cl[:, 10:380] - cr[:, 22:392]
    assert np.nanmax(np.abs(d - np.nanmedian(d))) < 0.6
    assert np.nanmedian(d) == pytest.approx(0.0, abs=0.6)
    off = np.nanmedian(cl - coord_l)
    assert np.isclose(off / 16.0, round(off / 16.0), atol=1e-3)


@pytest.mark.parametrize(("codes_per_dn", "valid"), [(5.0, True), (10.0, False)])
def test_modulation_floor_is_counted_in_read_noise_not_in_codes(
    codes_per_dn: float, valid: bool
) -> None:
    # B = 15 codes; the floor is 2 D800E DN = 1.83 sigma_read, i.e. 10 codes on a sensor
    # with 5 codes per DN and 20 codes on one with 10: the same fringes pass on the first only.
    x = np.linspace(0, 64, 256, dtype=np.float64)[None, :].repeat(4, 0)
    frames = fringe_frames(x, 16.0, 6, 15.0, 15.0)
    w = wrapped_phase(
        frames,
        black_level_dn=BLACK,
        saturation_dn=16383,
        gain_e_per_dn=GAIN / codes_per_dn,
        read_noise_e=3.0,
        min_modulation_ratio=0.0,
        max_sigma_rad=10.0,
    )
    assert bool(w.valid.all()) is valid
    assert bool(w.valid.any()) is valid
