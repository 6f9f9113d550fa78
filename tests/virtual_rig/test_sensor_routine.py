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
def test_a_reduced_preset_bins_d800e_pixels_same_dn_less_noise(preset: str) -> None:
    # k × k D800E pixels: k² the electrons and the mean DN of one pixel, so the
    # DN variance drops by k² (shot and read noise), plus the 1/12 DN² of rounding.
    k = round(Preset.named(preset).binning)
    binned, one = nominal_rig(preset).sensor, SensorModel()
    assert binned == SensorModel.binned(k)
    t = 0.04
    lux = np.full((400, 500), 0.3, np.float32)
    e_one = 0.3 * t * one.electrons_per_lux_s + one.dark_current_e_per_s * t
    dn = expose(lux, t, binned, frame_rng(2, "binned", 0)).astype(np.float64)
    signal = dn - binned.black_level_dn
    assert signal.mean() == pytest.approx(e_one / one.gain_e_per_dn, rel=0.002)
    var_one = (e_one + one.read_noise_e**2) / one.gain_e_per_dn**2
    assert signal.var() == pytest.approx(var_one / k**2 + 1.0 / 12.0, rel=0.05)
    assert expose(np.full(3, 1e4, np.float32), t, binned, None).max() == 16383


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
    meta = paper[0].metadata()
    assert (
        meta["simulated"] is True
        and meta["sensor_bits"] == 14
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
        assert frame.dtype == np.uint16 and frame.max() <= 16383
        expected = (cam.height, cam.width) if spec.kind == "fringe" else (cam.height, cam.width, 3)
        assert frame.shape == expected, spec.name
        assert frame.mean() > 1000, spec.name  # lit, well above the 600 DN black level


def test_contact_sheet_is_a_png(tmp_path: Path, true_sixteenth: Rig) -> None:
    truth = flat_truth(specular=0.5, roughness=0.05)
    frames = list(render_tile(truth, true_sixteenth, (0, 0), _small_routine(), seed=1))
    out = contact_sheet(frames, truth, tmp_path / "sheet.png")
    with Image.open(out) as im:
        assert im.format == "PNG" and im.width > 800 and im.height > 600
