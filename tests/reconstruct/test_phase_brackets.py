"""Exposure brackets in the phase step: each pixel takes the longest unsaturated exposure."""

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


def test_saturated_pixels_take_the_short_exposure() -> None:
    rng = np.random.default_rng(5)
    x = np.linspace(0, 64, 256)[None, :].repeat(40, 0)
    a = np.where(np.arange(256) < 128, 6000.0, 40.0)[None, :].repeat(40, 0)
    b = 0.8 * a
    base = frames_at(x, a, b, rng)
    long = frames_at(x, 8 * a, 8 * b, rng)  # the bright half saturates at 8x
    fused = _fused([(1.0, base), (8.0, long)])
    assert fused.exposure_index is not None
    assert (fused.exposure_index[:, :128] == 0).all() and (fused.exposure_index[:, 128:] == 1).all()
    assert fused.valid.all()
    truth = np.angle(np.exp(1j * 2 * np.pi * x / PERIOD))
    err = np.abs(np.angle(np.exp(1j * (fused.phase - truth))))
    assert err[:, :128].max() < 0.03 and np.median(err[:, 128:]) < 0.05
    # The bright half is the base exposure's, bit for bit.
    alone = _phase(base)
    assert np.array_equal(fused.phase[:, :128], alone.phase[:, :128])
    assert np.array_equal(fused.sigma_rad[:, :128], alone.sigma_rad[:, :128])
    # Saturated at the base exposure too: invalid.
    base[2][:5] = SAT
    long[2][:5] = SAT
    again = _fused([(1.0, base), (8.0, long)])
    assert not again.valid[:5].any() and again.valid[5:].all()


def test_an_all_saturated_bracket_changes_nothing() -> None:
    rng = np.random.default_rng(6)
    x = np.linspace(0, 32, 128)[None, :].repeat(20, 0)
    base = frames_at(x, np.full(x.shape, 3000.0), np.full(x.shape, 2000.0), rng)
    long = [np.full(x.shape, SAT, np.uint16) for _ in range(N)]
    alone = _phase(base)
    fused = _fused([(1.0, base), (8.0, long)])
    for k in ("phase", "modulation_dn", "offset_dn", "sigma_rad", "valid"):
        assert np.array_equal(getattr(alone, k), getattr(fused, k)), k
    assert alone.exposure_index is None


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
