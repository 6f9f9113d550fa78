"""Exposure brackets in the phase step: each frame takes the longest exposure unsaturated in it."""

from __future__ import annotations

import numpy as np
import pytest

from processing.reconstruct.errors import FrameInputError
from processing.reconstruct.height import fringe_set_from_names
from processing.reconstruct.phase import WrappedPhase, wrapped_phase, wrapped_phase_bracketed

BLACK, GAIN, READ, SAT = 600.0, 2.75, 3.0, 16383
N, PERIOD = 6, 16.0


def frames_at(
    coord: np.ndarray, a_dn: np.ndarray, b_dn: np.ndarray, rng: np.random.Generator
) -> list[np.ndarray]:
    """N noisy raw frames ``black + A + B cos(2π x / p + 2π k / N)`` (Poisson shot + read noise)."""
    out = []
    for k in range(N):
        mean = a_dn + b_dn * np.cos(2 * np.pi * coord / PERIOD + 2 * np.pi * k / N)
        e = rng.poisson(np.maximum(mean, 0) * GAIN) + rng.normal(0, READ, mean.shape)
        out.append(np.clip(np.round(e / GAIN + BLACK), 0, SAT).astype(np.uint16))
    return out


def _phase(frames: list[np.ndarray]) -> WrappedPhase:
    return wrapped_phase(
        frames, black_level_dn=BLACK, saturation_dn=SAT, gain_e_per_dn=GAIN, read_noise_e=READ
    )


def _fused(sets: list[tuple[float, list[np.ndarray]]]) -> WrappedPhase:
    return wrapped_phase_bracketed(
        sets, black_level_dn=BLACK, saturation_dn=SAT, gain_e_per_dn=GAIN, read_noise_e=READ
    )


def _predicted_sigma(a: float, b: float) -> float:
    var = (a * GAIN + READ**2) / GAIN**2 + 1 / 12
    return float(np.sqrt(var * 2 / N) / b)


def test_a_dark_patch_gets_the_brackets_lower_phase_noise() -> None:
    rng = np.random.default_rng(4)
    x = np.full((300, 300), 5.3)
    a, b, ratio = 4.0, 3.0, 8.0  # DN at the base exposure: dark, near the noise floor
    base = frames_at(x, np.full(x.shape, a), np.full(x.shape, b), rng)
    long = frames_at(x, np.full(x.shape, a * ratio), np.full(x.shape, b * ratio), rng)
    alone = _phase(base)
    fused = _fused([(1.0, base), (ratio, long)])
    assert fused.exposure_index is not None and (fused.exposure_index == 1).all()
    # σ falls by between √8 (shot noise) and 8 (read and rounding noise): 3.7x here.
    gain = _predicted_sigma(a, b) / _predicted_sigma(a * ratio, b * ratio)
    assert np.sqrt(ratio) < gain < ratio
    assert np.median(fused.sigma_rad) == pytest.approx(_predicted_sigma(a * ratio, b * ratio), 0.05)
    # The measured scatter falls by that much, and the fused σ predicts it.
    truth = np.angle(np.exp(1j * 2 * np.pi * 5.3 / PERIOD))

    def scatter(phase: np.ndarray) -> float:
        return float(np.std(np.angle(np.exp(1j * (phase - truth)))))

    assert scatter(alone.phase) / scatter(fused.phase) == pytest.approx(gain, rel=0.15)
    assert scatter(fused.phase) / float(np.median(fused.sigma_rad)) == pytest.approx(1.0, abs=0.1)
    # Modulation and offset are scaled to the base exposure; the base alone is invalid.
    assert float(np.median(fused.modulation_dn)) == pytest.approx(b, rel=0.1)
    assert float(np.median(fused.offset_dn)) == pytest.approx(a, rel=0.1)
    assert fused.valid.all() and alone.valid.mean() < 0.95  # B < 2 DN at the base: invalid


def test_saturated_pixels_take_the_short_exposure_for_their_saturated_frames() -> None:
    rng = np.random.default_rng(5)
    x = np.linspace(0, 64, 256)[None, :].repeat(40, 0)
    a = np.where(np.arange(256) < 128, 6000.0, 40.0)[None, :].repeat(40, 0)
    b = 0.8 * a
    base = frames_at(x, a, b, rng)
    long = frames_at(x, 8 * a, 8 * b, rng)  # the bright half saturates in some frames at 8x
    fused = _fused([(1.0, base), (8.0, long)])
    assert fused.exposure_index is not None  # the shortest exposure any frame used
    assert (fused.exposure_index[:, :128] == 0).all() and (fused.exposure_index[:, 128:] == 1).all()
    assert fused.valid.all()
    truth = np.angle(np.exp(1j * 2 * np.pi * x / PERIOD))
    err = np.abs(np.angle(np.exp(1j * (fused.phase - truth))))
    assert err[:, :128].max() < 0.03 and np.median(err[:, 128:]) < 0.05
    # The bright half's unsaturated 8x frames lower its σ below the base set's alone.
    alone = _phase(base)
    assert np.median(fused.sigma_rad[:, :128]) < np.median(alone.sigma_rad[:, :128])
    # Saturated in every exposure: invalid.
    base[2][:5] = SAT
    long[2][:5] = SAT
    again = _fused([(1.0, base), (8.0, long)])
    assert not again.valid[:5].any() and again.valid[5:].all()


def _two_of_six_saturated(
    rng: np.random.Generator, shape: tuple[int, int]
) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray]]:
    """Base and 8x frames of φ = −π/6, A = 1500, B = 1200 DN: at 8x frames 0 and 1
    (A + 0.87 B) saturate, the other four stay below 12 600 DN."""
    x = np.full(shape, -PERIOD / 12)
    a, b = np.full(shape, 1500.0), np.full(shape, 1200.0)
    return x, frames_at(x, a, b, rng), frames_at(x, 8 * a, 8 * b, rng)


def _merged_sigma(a: float, b: float, phi: float, multiplier_per_frame: list[float]) -> float:
    """σ_φ of the N-step sums over frames of unequal noise: frame k's level
    A + B cos(φ + δ_k) at the exposure it came from, in base units; c and s correlate."""
    d = 2 * np.pi * np.arange(N) / N
    m = np.array(multiplier_per_frame, float)
    level = a + b * np.cos(phi + d)
    var = (level * m * GAIN + READ**2) / (GAIN * m) ** 2 + 1 / 12 / m**2
    var_c, var_s = np.sum(np.cos(d) ** 2 * var), np.sum(np.sin(d) ** 2 * var)
    cov = np.sum(np.cos(d) * np.sin(d) * var)
    # c = (N B / 2) cos φ, s = −(N B / 2) sin φ; φ = atan2(−s, c)
    z = N * b / 2
    c, s = z * np.cos(phi), -z * np.sin(phi)
    return float(np.sqrt(s * s * var_c + c * c * var_s - 2 * c * s * cov) / z**2)


def test_two_saturated_frames_of_six_keep_the_brackets_phase_noise_unbiased() -> None:
    rng = np.random.default_rng(7)
    _, base, long = _two_of_six_saturated(rng, (200, 200))
    assert all((f >= SAT).all() for f in long[:2]) and all((f < 13000).all() for f in long[2:])
    fused, alone = _fused([(1.0, base), (8.0, long)]), _phase(base)
    assert fused.valid.all() and fused.exposure_index is not None
    assert (fused.exposure_index == 0).all()  # frames 0 and 1 are the base's
    phi = -np.pi / 6
    predicted = _merged_sigma(1500.0, 1200.0, phi, [1, 1, 8, 8, 8, 8])
    assert np.median(fused.sigma_rad) == pytest.approx(predicted, rel=0.02)
    # Between the base set's σ and the bracket's (all six at 8x: √8 = 2.8 times lower with
    # shot noise alone): the two base frames are the brightest, their noise enters the
    # N-step sums with the same weight as the others'. 1.6 times lower than the base here.
    all_long = _merged_sigma(1500.0, 1200.0, phi, [8] * 6)
    all_base = _merged_sigma(1500.0, 1200.0, phi, [1] * 6)
    assert np.median(alone.sigma_rad) == pytest.approx(all_base, rel=0.02)
    assert all_long < predicted < all_base / 1.5
    err = np.angle(np.exp(1j * (fused.phase - phi)))
    assert float(np.std(err)) == pytest.approx(predicted, rel=0.05)
    assert abs(float(np.mean(err))) < 4 * predicted / np.sqrt(err.size)  # unbiased
    assert float(np.median(fused.modulation_dn)) == pytest.approx(1200.0, rel=0.01)
    assert float(np.median(fused.offset_dn)) == pytest.approx(1500.0, rel=0.01)


def test_sigma_formula_matches_a_monte_carlo_over_mixed_frames() -> None:
    # Phase along columns; every row is another noise draw. At 8x, 1 or 2 of the
    # six frames saturate depending on the phase.
    rng = np.random.default_rng(8)
    x = np.linspace(0, PERIOD, 48, endpoint=False)[None, :].repeat(3000, 0)
    a, b = np.full(x.shape, 1300.0), np.full(x.shape, 1250.0)
    base, long = frames_at(x, a, b, rng), frames_at(x, 8 * a, 8 * b, rng)
    saturated = sum((f >= SAT).astype(int) for f in long)
    assert set(np.unique(saturated).tolist()) == {1, 2}
    fused = _fused([(1.0, base), (8.0, long)])
    truth = np.angle(np.exp(1j * 2 * np.pi * x / PERIOD))
    err = np.angle(np.exp(1j * (fused.phase - truth)))
    ratio = err.std(axis=0) / np.median(fused.sigma_rad, axis=0)
    assert np.all(np.abs(ratio - 1) < 0.1), ratio  # 3000 draws: 1.3 % scatter of a std
    assert abs(float(np.mean(ratio)) - 1) < 0.02


def test_frames_all_from_one_exposure_match_that_set_alone() -> None:
    rng = np.random.default_rng(9)
    x = np.linspace(0, 64, 256)[None, :].repeat(30, 0)
    base = frames_at(x, np.full(x.shape, 300.0), np.full(x.shape, 250.0), rng)
    long = frames_at(x, np.full(x.shape, 2400.0), np.full(x.shape, 2000.0), rng)
    fused = _fused([(1.0, base), (8.0, long)])
    alone = _phase(long)
    assert fused.exposure_index is not None and (fused.exposure_index == 1).all()
    # Rescaled to base units ((I − black) / 8: exact), summed in another order: float rounding.
    dphi = np.angle(np.exp(1j * (fused.phase.astype(np.float64) - alone.phase)))
    assert np.abs(dphi).max() < 2e-5
    np.testing.assert_allclose(fused.sigma_rad, alone.sigma_rad, rtol=2e-5)
    np.testing.assert_allclose(fused.modulation_dn * 8, alone.modulation_dn, rtol=2e-5)
    np.testing.assert_allclose(fused.offset_dn * 8, alone.offset_dn, rtol=2e-5, atol=1e-3)
    assert np.array_equal(fused.valid, alone.valid)


def test_an_all_saturated_bracket_changes_nothing() -> None:
    rng = np.random.default_rng(6)
    x = np.linspace(0, 32, 128)[None, :].repeat(20, 0)
    base = frames_at(x, np.full(x.shape, 3000.0), np.full(x.shape, 2000.0), rng)
    long = [np.full(x.shape, SAT, np.uint16) for _ in range(N)]
    alone = _phase(base)
    fused = _fused([(1.0, base), (8.0, long)])
    dphi = np.angle(np.exp(1j * (fused.phase.astype(np.float64) - alone.phase)))
    assert np.abs(dphi).max() < 2e-5
    for k in ("modulation_dn", "offset_dn", "sigma_rad"):
        np.testing.assert_allclose(getattr(fused, k), getattr(alone, k), rtol=2e-5, err_msg=k)
    assert np.array_equal(fused.valid, alone.valid)
    assert fused.exposure_index is not None and (fused.exposure_index == 0).all()
    assert alone.exposure_index is None


def test_a_frame_saturated_in_every_exposure_is_invalid() -> None:
    rng = np.random.default_rng(10)
    x, base, long = _two_of_six_saturated(rng, (20, 20))
    base[0][:, :10] = SAT  # frame 0 saturates at the base too on the left half
    fused = _fused([(1.0, base), (8.0, long)])
    assert not fused.valid[:, :10].any() and fused.valid[:, 10:].all()
    everywhere = _fused([(1.0, [np.full(x.shape, SAT, np.uint16)] * N), (8.0, long)])
    assert not everywhere.valid.any()


def test_bad_bracket_input_is_refused() -> None:
    f = [np.zeros((4, 4), np.uint16)] * N
    with pytest.raises(FrameInputError, match="start at 1 and ascend"):
        _fused([(1.0, f), (0.5, f)])
    with pytest.raises(FrameInputError, match=r"bracket x8\) has shape"):
        _fused([(1.0, f), (8.0, [np.zeros((4, 5), np.uint16)] * N)])
    with pytest.raises(FrameInputError, match="has 3 frames"):
        _fused([(1.0, f), (8.0, f[:3])])


def test_fringe_set_finds_brackets_by_name_and_exposure() -> None:
    base = [
        f"{c}_fringe_{d}_p16_s{k}" for c in ("left", "right") for d in ("h", "v") for k in range(6)
    ]
    exp = {n: 0.05 for n in base} | {n + "_x8": 0.4 for n in base}
    fs = fringe_set_from_names([*base, *(n + "_x8" for n in base)], (16.0,), (6,), exp)
    assert fs.brackets == (("_x8", pytest.approx(8.0)),)
    assert fs.names("left", "h", 0, "_x8")[0] == "left_fringe_h_p16_s0_x8"
    assert fringe_set_from_names(base, (16.0,), (6,), exp).brackets == ()
    with pytest.raises(FrameInputError, match="bracket frame 'right_fringe_v_p16_s5_x8'"):
        fringe_set_from_names([*base, *(n + "_x8" for n in base[:-1])], (16.0,), (6,), exp)
    exp["left_fringe_h_p16_s3_x8"] = 0.3
    with pytest.raises(FrameInputError, match="not one multiple"):
        fringe_set_from_names([*base, *(n + "_x8" for n in base)], (16.0,), (6,), exp)


def _reference(sets: list[tuple[float, list[np.ndarray]]]) -> tuple[np.ndarray, ...]:
    """Per-frame merge written out in float64: phase, σ_φ, exposure index, saturated."""
    d = 2 * np.pi * np.arange(N) / N
    raw = np.stack([np.stack(f) for _, f in sets]).astype(float)  # (exposure, k, H, W)
    mult = np.array([m for m, _ in sets])
    unsat = raw < SAT
    # The longest exposure unsaturated in each frame (the base where none is).
    j = np.where(unsat.any(0), len(sets) - 1 - np.argmax(unsat[::-1], axis=0), 0)
    v = (np.take_along_axis(raw, j[None], 0)[0] - BLACK) / mult[j]
    c = np.tensordot(np.cos(d), v, 1)
    s = np.tensordot(np.sin(d), v, 1)
    a = v.mean(0)
    level = a + 2 / N * (c * np.cos(d)[:, None, None] + s * np.sin(d)[:, None, None])
    level = np.maximum(a, 0) + (level - a)
    m = mult[j]
    var = level / (GAIN * m) + (READ**2 / GAIN**2 + 1 / 12) / m**2
    cc, ss = np.cos(d)[:, None, None], np.sin(d)[:, None, None]
    var_c, var_s, cov = (cc**2 * var).sum(0), (ss**2 * var).sum(0), (cc * ss * var).sum(0)
    z2 = c * c + s * s
    sigma = np.sqrt(s * s * var_c + c * c * var_s - 2 * c * s * cov) / z2
    saturated = np.asarray((~unsat.any(0)).any(0))
    return np.arctan2(-s, c), np.asarray(sigma), np.asarray(j.min(0)), saturated


def test_three_exposures_merge_like_a_per_pixel_reference() -> None:
    rng = np.random.default_rng(11)
    x = np.linspace(0, 64, 192)[None, :].repeat(24, 0)
    a = np.geomspace(40.0, 3000.0, 192)[None, :].repeat(24, 0)  # some frames saturate at 4x
    sets = [(m, frames_at(x, m * a, 0.8 * m * a, rng)) for m in (1.0, 4.0, 8.0)]
    fused = _fused(sets)
    phase, sigma, shortest, saturated = _reference(sets)
    assert fused.exposure_index is not None
    assert {0, 1, 2}.issubset(set(np.unique(fused.exposure_index).tolist()))
    assert np.array_equal(fused.exposure_index, shortest)
    assert not saturated.any() and fused.valid.all()
    assert np.abs(np.angle(np.exp(1j * (fused.phase - phase)))).max() < 3e-4  # cv2.phase
    np.testing.assert_allclose(fused.sigma_rad, sigma, rtol=1e-4)
