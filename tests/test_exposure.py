"""processing.exposure: metering the fringe exposure from colour frames, with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from processing.exposure import (
    ExposurePolicy,
    FringeExposure,
    fixed_fringe_exposure,
    meter_fringe_exposure,
)

BLACK = 600.0
MAX_DN = 16383
FULL = MAX_DN - BLACK


def _frame(levels_net: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint16 with the given net DN (H, W) in every channel."""
    dn = np.rint(levels_net + BLACK).clip(0, MAX_DN).astype(np.uint16)
    return np.repeat(dn[..., None], 3, axis=2)


def _meter(
    frames: list[np.ndarray],
    policy: ExposurePolicy,
    exposure_s: float = 0.04,
    nominal_fringe_s: float = 0.04,
) -> FringeExposure:
    return meter_fringe_exposure(
        frames,
        exposure_s=exposure_s,
        nominal_fringe_s=nominal_fringe_s,
        black_level_dn=BLACK,
        max_dn=MAX_DN,
        policy=policy,
    )


def test_uniform_frame_reaches_target_level() -> None:
    # A flat 20 % of full scale: the base exposure is 0.85 / 0.2 = 4.25 x longer.
    f = _frame(np.full((40, 60), 0.2 * FULL))
    got = _meter([f], ExposurePolicy(sample_step=1, bracket_ratio=1.0))
    level = (round(0.2 * FULL + BLACK) - BLACK) / FULL
    assert got.base_s == pytest.approx(0.04 * 0.85 / level, rel=1e-9)
    assert got.metered_fraction == pytest.approx(0.85, rel=1e-9)
    assert got.brackets == ()
    assert got.clipped_fraction == 0.0


def test_percentile_ignores_a_few_specular_pixels() -> None:
    # 0.05 % of the pixels at saturation sit above the 99.9th percentile: metered on the rest.
    rng = np.random.default_rng(1)
    net = np.full((100, 200), 0.3 * FULL)
    hot = rng.choice(net.size, 10, replace=False)
    net.flat[hot] = FULL
    got = _meter([_frame(net)], ExposurePolicy(sample_step=1, bracket_ratio=1.0))
    assert got.metered_fraction == pytest.approx(0.85, rel=1e-6)
    assert got.clipped_fraction == pytest.approx(10 / net.size)


def test_gain_limits() -> None:
    dim = _frame(np.full((20, 20), 0.01 * FULL))  # would want 85 x: capped at 8 x
    got = _meter([dim], ExposurePolicy(sample_step=1, bracket_ratio=1.0))
    assert got.base_s == pytest.approx(0.04 * 8.0)
    bright = _frame(np.full((20, 20), FULL))  # clipped: wants 0.85 x
    got = _meter([bright], ExposurePolicy(sample_step=1, min_gain=0.9, bracket_ratio=1.0))
    assert got.base_s == pytest.approx(0.04 * 0.9)
    assert got.clipped_fraction == 1.0


def test_colour_exposure_and_nominal_differ() -> None:
    # Colour at 0.02 s at 40 %: 0.85 of full needs 0.02 x 0.85 / 0.4 s, whatever the nominal.
    f = _frame(np.full((10, 10), 0.4 * FULL))
    got = _meter([f], ExposurePolicy(sample_step=1, bracket_ratio=1.0), exposure_s=0.02)
    assert got.base_s == pytest.approx(0.02 * 0.85 / ((round(0.4 * FULL + BLACK) - BLACK) / FULL))


def test_dark_share_triggers_bracket() -> None:
    # Bright half at 0.85 after metering (scale 1), dark quarter at 5 % (< 1/8 of full scale).
    net = np.full((40, 40), 0.85 * FULL)
    net[:10] = 0.05 * FULL
    f = _frame(net)
    got = _meter([f], ExposurePolicy(sample_step=1, percentile=100.0))
    assert got.base_s == pytest.approx(0.04, rel=1e-4)
    assert got.dark_fraction == pytest.approx(0.25)
    assert got.brackets == (8.0,)
    # The same frame with a larger share allowed: no bracket.
    got = _meter([f], ExposurePolicy(sample_step=1, percentile=100.0, bracket_dark_fraction=0.3))
    assert got.brackets == ()
    # Pixels at 1/8 of full scale or above are not dark.
    net[:10] = 0.13 * FULL
    got = _meter([_frame(net)], ExposurePolicy(sample_step=1, percentile=100.0))
    assert got.dark_fraction == 0.0 and got.brackets == ()


def test_dark_test_reads_the_fringe_channel() -> None:
    # Red and blue bright, green dark: the fringes (green) are dark.
    f = _frame(np.full((20, 20), 0.85 * FULL))
    f[..., 1] = int(BLACK + 0.01 * FULL)
    got = _meter([f], ExposurePolicy(sample_step=1))
    assert got.dark_fraction == 1.0 and got.brackets == (8.0,)
    got = _meter([f], ExposurePolicy(sample_step=1, fringe_channel=0))
    assert got.dark_fraction == 0.0 and got.brackets == ()


def test_two_cameras_most_restrictive_wins() -> None:
    bright = _frame(np.full((30, 30), 0.5 * FULL))
    dark = _frame(np.full((20, 25), 0.1 * FULL))
    policy = ExposurePolicy(sample_step=1)
    both = _meter([dark, bright], policy)
    alone = _meter([bright], policy)
    # The exposure is the bright camera's (it would clip first) ...
    assert both.base_s == pytest.approx(alone.base_s)
    assert both.metered_fraction == pytest.approx(0.85, rel=1e-6)
    # ... and the bracket is the dark camera's (0.1 x 1.7 = 0.17 > 1/8: not dark; at 0.05: dark).
    assert both.dark_fraction == 0.0
    darker = _frame(np.full((20, 25), 0.05 * FULL))
    got = _meter([bright, darker], policy)
    assert got.dark_fraction == 1.0 and got.brackets == (8.0,)


def test_subsampling_meters_the_same_uniform_scene() -> None:
    rng = np.random.default_rng(3)
    net = rng.uniform(0.1, 0.3, (200, 300)) * FULL
    a = _meter([_frame(net)], ExposurePolicy(sample_step=1))
    b = _meter([_frame(net)], ExposurePolicy(sample_step=4))
    assert b.base_s == pytest.approx(a.base_s, rel=0.01)


def test_brackets_disabled() -> None:
    f = _frame(np.full((10, 10), 0.001 * FULL))
    got = _meter([f], ExposurePolicy(sample_step=1, bracket_ratio=1.0))
    assert got.brackets == () and got.dark_fraction == 0.0


def test_fixed_exposure() -> None:
    got = fixed_fringe_exposure(0.04)
    assert got.base_s == 0.04 and got.brackets == ()
    assert got.record()["brackets"] == []
    with pytest.raises(ValueError, match="nominal_fringe_s"):
        fixed_fringe_exposure(0.0)


@pytest.mark.parametrize(
    ("frames", "match"),
    [
        ([], "no colour frames"),
        ([np.zeros((4, 4, 3), np.float32)], "colour frame 0 is not uint16"),
        ([np.zeros((4, 4, 3), np.uint16), np.zeros((4, 4), np.uint16)], "colour frame 1 has shape"),
        ([np.zeros((4, 4, 4), np.uint16)], r"expected \(H, W, 3\)"),
    ],
)
def test_bad_frames(frames: list[np.ndarray], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        _meter(frames, ExposurePolicy())


def test_bad_settings() -> None:
    f = [np.zeros((4, 4, 3), np.uint16)]
    with pytest.raises(ValueError, match="exposures must be > 0"):
        _meter(f, ExposurePolicy(), exposure_s=0.0)
    with pytest.raises(ValueError, match="must exceed the black level"):
        meter_fringe_exposure(
            f,
            exposure_s=0.04,
            nominal_fringe_s=0.04,
            black_level_dn=700,
            max_dn=600,
            policy=ExposurePolicy(),
        )
    for bad in (
        {"target_fraction": 0.0},
        {"percentile": 101.0},
        {"max_gain": 0.5},
        {"min_gain": 0.0},
        {"bracket_dark_fraction": 2.0},
        {"fringe_channel": 3},
        {"sample_step": 0},
    ):
        with pytest.raises(ValueError, match="ExposurePolicy"):
            ExposurePolicy(**bad)


def test_masks_meter_only_the_painting() -> None:
    # The right third is the black surround beyond the painting's edge: without a mask
    # it is "dark" and brackets the tile; with the painting's mask it is left out.
    net = np.full((30, 60), 0.4 * FULL)
    net[:, 40:] = 0.0
    f = _frame(net)
    mask = np.zeros((30, 60), bool)
    mask[:, :40] = True
    policy = ExposurePolicy(sample_step=1)
    plain = _meter([f], policy)
    assert plain.dark_fraction == pytest.approx(1 / 3) and plain.brackets == (8.0,)
    got = meter_fringe_exposure(
        [f, f],
        exposure_s=0.04,
        nominal_fringe_s=0.04,
        black_level_dn=BLACK,
        max_dn=MAX_DN,
        policy=policy,
        masks=[mask, None],  # None: every pixel of that camera
    )
    assert got.dark_fraction == pytest.approx(1 / 3)  # the unmasked camera still sees it
    got = meter_fringe_exposure(
        [f], exposure_s=0.04, nominal_fringe_s=0.04, black_level_dn=BLACK, max_dn=MAX_DN,
        policy=policy, masks=[mask],
    )  # fmt: skip
    assert got.dark_fraction == 0.0 and got.brackets == ()
    assert got.metered_fraction == pytest.approx(0.85, rel=1e-6)
    assert got.metered_share == pytest.approx(2 / 3) and plain.metered_share == 1.0
    for masks, match in (
        ([mask, mask], "2 masks for 1 colour frames"),
        ([mask[:, :10]], "mask 0 has shape"),
        ([np.zeros((30, 60), bool)], "selects no sampled pixel"),
        ([mask.astype(np.uint8)], "not a bool array"),
    ):
        with pytest.raises(ValueError, match=match):
            meter_fringe_exposure(
                [f], exposure_s=0.04, nominal_fringe_s=0.04, black_level_dn=BLACK,
                max_dn=MAX_DN, policy=policy, masks=masks,  # type: ignore[arg-type]
            )  # fmt: skip


def test_record_round_trips_and_checks_its_types() -> None:
    fe = FringeExposure(0.075, (8.0,), 0.85, 0.3, 0.0, metered_share=0.42)
    back = FringeExposure.from_record(fe.record())
    assert back == fe
    # A record from before masks existed metered the whole frame.
    old = {k: v for k, v in fe.record().items() if k != "metered_share"}
    assert FringeExposure.from_record(old).metered_share == 1.0
    for key, value, match in (
        ("base_s", "0.075", "base_s = '0.075' is not a number"),
        ("brackets", 8.0, "brackets = 8.0 is not a list"),
        ("brackets", [8.0, None], "brackets = None is not a number"),
        ("dark_fraction", True, "dark_fraction = True is not a number"),
        ("metered_share", None, "metered_share = None is not a number"),
    ):
        with pytest.raises(ValueError, match=match):
            FringeExposure.from_record({**fe.record(), key: value})
    missing = {k: v for k, v in fe.record().items() if k != "clipped_fraction"}
    with pytest.raises(ValueError, match="clipped_fraction is missing"):
        FringeExposure.from_record(missing)


def test_painting_margin_is_checked() -> None:
    assert ExposurePolicy().painting_margin_mm == 10.0
    assert ExposurePolicy(painting_margin_mm=None).painting_margin_mm is None
    with pytest.raises(ValueError, match="painting_margin_mm must be >= 0"):
        ExposurePolicy(painting_margin_mm=-1.0)
