"""Sensor statistics, determinism, the tile routine and the contact sheet."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from virtual_rig_fixtures import flat_truth

from processing.virtual_rig import (
    Exposures,
    PatternSet,
    Preset,
    Rig,
    SensorModel,
    contact_sheet,
    nominal_rig,
    render_tile,
    tile_routine,
)
from processing.virtual_rig.errors import RenderError
from processing.virtual_rig.sensor import expose, frame_rng


@pytest.mark.parametrize("electrons", [25.0, 2000.0])
def test_shot_and_read_noise_statistics(electrons: float) -> None:
    s = SensorModel()
    t = 0.1
    lux = np.full(
        (400, 500),
        (electrons - s.dark_current_e_per_s * t) / (t * s.electrons_per_lux_s),
        np.float32,
    )
    dn = expose(lux, t, s, frame_rng(5, "stats", 0)).astype(np.float64)
    signal = dn - s.black_level_dn
    assert signal.mean() * s.gain_e_per_dn == pytest.approx(electrons, rel=0.01)
    var_e = (electrons + s.read_noise_e**2) / s.gain_e_per_dn**2 + 1.0 / 12.0  # + quantisation
    assert signal.var() == pytest.approx(var_e, rel=0.03)


@pytest.mark.parametrize("preset", ["eighth", "sixteenth"])
def test_a_reduced_preset_bins_d800e_pixels_in_quarter_dn_less_noise(preset: str) -> None:
    # k × k D800E pixels: k² the electrons and the mean DN of one pixel in
    # quarter-DN codes, so the variance drops by k² (shot and read noise), plus
    # the 1/12 code² of rounding.
    k = round(Preset.named(preset).binning)
    binned, one = nominal_rig(preset).sensor, SensorModel()
    assert binned == SensorModel.binned(k)
    assert (binned.bits, binned.black_level_dn, binned.max_dn) == (16, 2400.0, 4 * 16383)
    t = 0.04
    lux = np.full((400, 500), 0.3, np.float32)
    e_one = 0.3 * t * one.electrons_per_lux_s + one.dark_current_e_per_s * t
    codes = expose(lux, t, binned, frame_rng(2, "binned", 0)).astype(np.float64)
    signal = codes - binned.black_level_dn
    assert signal.mean() == pytest.approx(4 * e_one / one.gain_e_per_dn, rel=0.002)
    var_one = (e_one + one.read_noise_e**2) / one.gain_e_per_dn**2
    assert signal.var() == pytest.approx(16 * var_one / k**2 + 1.0 / 12.0, rel=0.05)


@pytest.mark.parametrize("k", [8, 16, 64])
def test_a_binned_mean_is_kept_to_a_quarter_dn_and_saturates_like_the_d800e(k: int) -> None:
    binned, one = SensorModel.binned(k), SensorModel()
    t = 0.04
    # A fine ramp from black to beyond saturation, noise off: the expectation.
    e_one = np.linspace(0.0, 1.2 * one.full_well_e, 200_001)
    lux = ((e_one - one.dark_current_e_per_s * t) / (t * one.electrons_per_lux_s)).astype(
        np.float32
    )
    codes = expose(lux, t, binned, None).astype(np.float64)
    exact_dn = np.minimum(e_one / one.gain_e_per_dn + one.black_level_dn, one.max_dn)
    err_dn = codes / 4 - exact_dn
    assert np.abs(err_dn).max() <= 0.125 + 1e-3  # rounding to 1/4 DN (float32 sums: 1e-3)
    assert codes.max() == binned.max_dn == 4 * one.max_dn
    # The clip is the D800E's in electrons: both saturate at the same illuminance,
    # up to where each rounds onto its top code (1/2 DN and 1/8 DN below it).
    first_one = e_one[np.argmax(expose(lux, t, one, None) == one.max_dn)]
    first_binned = e_one[np.argmax(codes == binned.max_dn)]
    assert 0 < first_binned - first_one <= (0.5 - 0.125) * one.gain_e_per_dn + 0.5


def test_the_full_preset_is_the_d800e_exactly() -> None:
    assert nominal_rig("full").sensor == SensorModel.binned(1) == SensorModel()
    s = SensorModel()
    assert (s.bits, s.black_level_dn, s.max_dn, s.gain_e_per_dn) == (14, 600.0, 16383, 2.75)


@pytest.mark.parametrize(
    ("fields", "message"),
    [({"bits": 17}, "1..16"), ({"max_dn": 16384}, "fit in 14 bits"), ({"max_dn": 600}, "exceed")],
)
def test_a_sensor_that_cannot_be_stored_is_refused(fields: dict, message: str) -> None:  # type: ignore[type-arg]
    with pytest.raises(RenderError, match=message):
        SensorModel(**fields)


def test_exposure_is_linear_saturates_and_stays_14_bit() -> None:
    s = SensorModel()
    lux = np.array([0.0, 0.1, 0.2, 1e4], np.float32)
    dn = expose(lux, 0.04, s, None)
    assert dn.dtype == np.uint16
    assert dn[0] == round(s.black_level_dn + s.dark_current_e_per_s * 0.04 / s.gain_e_per_dn)
    assert (dn[2] - s.black_level_dn) == pytest.approx(2 * (dn[1] - s.black_level_dn), abs=1)
    assert dn[3] == 16383
    noisy = expose(np.full(1000, 1e4, np.float32), 0.04, s, frame_rng(1, "sat", 0))
    assert noisy.max() == 16383


def test_paper_routine_has_28_frames_and_multi_frequency_52() -> None:
    paper = tile_routine(PatternSet.paper())
    assert len(paper) == 28
    assert sum(f.kind == "fringe" for f in paper) == 24
    assert [f.polarizer_deg for f in paper if f.kind == "gloss"] == [0.0, 90.0]
    assert "left_fringe_h_p16_s3" in {f.name for f in paper}
    multi = tile_routine(
        PatternSet.multi_frequency(),
        polarizer_angles=(0.0, 45.0, 90.0),
        exposures=Exposures(gloss_s=0.2),
    )
    assert len(multi) == 3 * 4 * 2 * 2 + 2 + 3
    assert all(f.exposure_s == 0.2 for f in multi if f.kind == "gloss")
    assert len({f.name for f in multi}) == len(multi)
    meta = next(f for f in paper if f.kind == "fringe").metadata(
        sensor_bits=nominal_rig("eighth").sensor.bits
    )
    assert (
        meta["simulated"] is True
        and meta["sensor_bits"] == 16
        and meta["pattern_period_px"] == 16.0
    )


def _small_routine() -> tuple:  # type: ignore[type-arg]
    r = tile_routine(PatternSet.paper())
    return tuple(f for f in r if f.step in (None, 0))


def test_same_seed_same_bytes_other_seed_other_bytes_any_worker_count(true_sixteenth: Rig) -> None:
    truth = flat_truth(specular=0.5, roughness=0.05)
    routine = _small_routine()
    a = dict(render_tile(truth, true_sixteenth, (3.0, -2.0), routine, seed=7))
    b = dict(render_tile(truth, true_sixteenth, (3.0, -2.0), routine, seed=7, workers=2))
    c = dict(render_tile(truth, true_sixteenth, (3.0, -2.0), routine, seed=8))
    assert [f.name for f in a] == [f.name for f in routine]
    for f in routine:
        assert a[f].tobytes() == b[f].tobytes(), f.name
        assert a[f].tobytes() != c[f].tobytes(), f.name


def test_frame_shapes_and_raw_range(true_sixteenth: Rig) -> None:
    cam = true_sixteenth.cam_left
    for spec, frame in render_tile(
        flat_truth(albedo=0.9), true_sixteenth, (0, 0), _small_routine(), seed=1
    ):
        assert frame.dtype == np.uint16 and frame.max() <= true_sixteenth.sensor.max_dn
        expected = (cam.height, cam.width) if spec.kind == "fringe" else (cam.height, cam.width, 3)
        assert frame.shape == expected, spec.name
        # Lit: well above the black level (2400 quarter-DN codes at 1/16).
        assert frame.mean() > true_sixteenth.sensor.black_level_dn + 1000, spec.name


def test_contact_sheet_is_a_png(tmp_path: Path, true_sixteenth: Rig) -> None:
    truth = flat_truth(specular=0.5, roughness=0.05)
    frames = list(render_tile(truth, true_sixteenth, (0, 0), _small_routine(), seed=1))
    out = contact_sheet(
        frames, truth, tmp_path / "sheet.png", black_level_dn=true_sixteenth.sensor.black_level_dn
    )
    with Image.open(out) as im:
        assert im.format == "PNG" and im.width > 800 and im.height > 600
