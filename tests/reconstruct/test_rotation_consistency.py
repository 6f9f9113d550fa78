"""The rotation-consistency statistic on constructed scans: known turns, offsets and differences."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from processing.reconstruct.rotation_consistency import (
    RotatedScan,
    RotationConsistencyError,
    rotation_consistency,
    to_painting_frame,
)
from processing.stitching.resample import sample_translated
from processing.synthetic.paintings import make_painting

SHAPE = (320, 320)  # the upright "painting", px
CROP = (120, 200)  # one scan's map before the turn, px


def _fields(seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    lum = gaussian_filter(rng.normal(size=SHAPE), 3).astype(np.float32)
    gloss = gaussian_filter(rng.normal(size=SHAPE), 2)
    gloss = 0.2 + 0.6 * (gloss - gloss.min()) / (gloss.max() - gloss.min())  # in [0.2, 0.8]
    return lum, gloss.astype(np.float32)


def _scan(
    rot: int,
    origin: tuple[float, float],
    lum: np.ndarray,
    gloss: np.ndarray,
    masked: np.ndarray | None = None,
) -> RotatedScan:
    """A scan whose pixel (r, c), before the turn, sees the painting at ``origin + (r, c)``.

    Fractional origins are sampled with the Keys kernel (the painting is smooth).
    """
    window = (0, CROP[0], 0, CROP[1])
    ok = np.ones(SHAPE, bool)
    origin_px = (-origin[0], -origin[1])
    g, _ = sample_translated(gloss, ok, origin_px=origin_px, window=window)
    f, _ = sample_translated(lum, ok, origin_px=origin_px, window=window)
    m = np.zeros(CROP, bool)
    if masked is not None:
        r, c = round(origin[0]), round(origin[1])
        m = masked[r : r + CROP[0], c : c + CROP[1]]
    k = rot // 90
    turn = lambda a: np.ascontiguousarray(np.rot90(a, k))  # noqa: E731  (the painting turns CCW)
    return RotatedScan(
        rotation_deg=rot,
        gloss=turn(g),
        masked=turn(m),
        measured=np.ones(turn(g).shape, bool),
        features=turn(f)[None],
    )


def test_turning_back_inverts_the_simulators_rotation() -> None:
    upright = make_painting("astronaut", size_mm=(30.0, 20.0), pixel_mm=0.5, seed=2)
    for rot in (0, 90, 180, 270):
        turned = upright.rotated(rot)
        np.testing.assert_array_equal(to_painting_frame(turned.specular, rot), upright.specular)
        np.testing.assert_array_equal(to_painting_frame(turned.albedo, rot), upright.albedo)


def test_known_turns_and_integer_offsets_register_exactly_and_give_sigma_zero() -> None:
    lum, gloss = _fields()
    origins = {0: (50, 40), 90: (60, 45), 180: (47, 33), 270: (55, 50)}
    scans = [_scan(r, o, lum, gloss) for r, o in origins.items()]
    res = rotation_consistency(scans, pixel_mm=0.4)
    for r, o in origins.items():
        expect = (o[0] - origins[0][0], o[1] - origins[0][1])
        assert res.registrations[r].shift_px == pytest.approx(expect, abs=1e-3)
    assert [p.label for p in res.pairs] == [
        "I90 - I0",
        "I180 - I0",
        "I270 - I0",
        "I90 - I180",
        "I270 - I180",
        "I270 - I90",
    ]
    for p in res.pairs:
        assert p.unmasked.std_pct == pytest.approx(0.0, abs=1e-3)
        assert p.unmasked.mean_pct == pytest.approx(0.0, abs=1e-3)
        assert p.unmasked.n_px == res.region_px > 0.5 * CROP[0] ** 2


def test_a_subpixel_offset_is_recovered_and_resampled_away() -> None:
    lum, gloss = _fields(seed=4)
    origins = {0: (50.0, 40.0), 180: (57.3, 44.6)}
    scans = [_scan(r, o, lum, gloss) for r, o in origins.items()]
    res = rotation_consistency(scans, pixel_mm=0.4, margin_px=3)
    assert res.registrations[180].shift_px == pytest.approx((7.3, 4.6), abs=0.05)
    (pair,) = res.pairs
    # nearest-pixel alignment leaves the 0.3 / 0.4 px misalignment in the difference
    nearest = rotation_consistency(scans, pixel_mm=0.4, margin_px=3, subpixel=False).pairs[0]
    assert pair.unmasked.std_pct < 0.25 < nearest.unmasked.std_pct


def test_an_injected_difference_gives_its_mean_and_sigma_in_percent_of_the_range() -> None:
    lum, gloss = _fields(seed=7)
    o = (100, 100)
    # The reference holds the range ends 0 and 1 (unmasked there, masked in the others).
    ends = np.zeros(SHAPE, bool)
    ends[o[0] + 60, o[1] + 80] = ends[o[0] + 60, o[1] + 81] = True
    ref_gloss = gloss.copy()
    ref_gloss[o[0] + 60, o[1] + 80], ref_gloss[o[0] + 60, o[1] + 81] = 0.0, 1.0
    rows, cols = np.indices(SHAPE)
    checker = np.where((rows + cols) % 2 == 0, 1.0, -1.0)
    mu, sd = 0.03, 0.05  # of the 0..1 range: 3 % and 5 %
    scans = [
        _scan(0, o, lum, ref_gloss),
        _scan(90, o, lum, (ref_gloss + mu + sd * checker).astype(np.float32), masked=ends),
        _scan(180, o, lum, ref_gloss, masked=ends),
    ]
    res = rotation_consistency(scans, pixel_mm=0.4)
    assert res.gloss_range == pytest.approx((0.0, 1.0))
    by = {p.label: p for p in res.pairs}
    for label, sign in (("I90 - I0", 1.0), ("I90 - I180", 1.0)):
        u = by[label].unmasked
        assert u.mean_pct == pytest.approx(sign * 100 * mu, abs=1e-3)
        assert u.std_pct == pytest.approx(100 * sd, abs=1e-3)
        assert u.n_px == res.region_px - 2
        assert by[label].masked.n_px == 2
    assert by["I180 - I0"].unmasked.std_pct == pytest.approx(0.0, abs=1e-4)
    assert by["I180 - I0"].all.std_pct == pytest.approx(0.0, abs=1e-4)


def test_scans_that_do_not_overlap_or_repeat_a_rotation_are_refused() -> None:
    lum, gloss = _fields()
    with pytest.raises(RotationConsistencyError, match="distinct rotations"):
        rotation_consistency([_scan(0, (0, 0), lum, gloss)] * 2, pixel_mm=0.4)
    with pytest.raises(RotationConsistencyError, match="rotation must be one of"):
        rotation_consistency(
            [_scan(0, (0, 0), lum, gloss), _scan(45, (0, 0), lum, gloss)], pixel_mm=0.4
        )
