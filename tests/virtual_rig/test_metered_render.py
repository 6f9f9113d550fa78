"""A metered tile: the colour frames meter the fringe exposure, then the fringes render at it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from processing.archive.errors import TilingError
from processing.exposure import ExposurePolicy
from processing.synthetic.metering import MeteredTileRender, planned_routine
from processing.synthetic.simulate_scan import SimulationRequest, simulate_scan
from processing.virtual_rig import PaintingTruth, PatternSet, Rig, render_tile
from tests.virtual_rig.virtual_rig_fixtures import flat_truth


def _metered(truth: PaintingTruth, rig: Rig) -> tuple[MeteredTileRender, dict[str, np.ndarray]]:
    m = MeteredTileRender(PatternSet.paper(), (0.0, 90.0), ExposurePolicy(), rig.sensor)
    frames = render_tile(
        truth, rig, (0.0, 0.0), m.first_frames(), seed=2, then=m.rest_of_routine, noise=False
    )
    return m, {spec.name: img for spec, img in frames}


def test_a_bright_tile_is_metered_to_the_target_without_a_bracket(true_sixteenth: Rig) -> None:
    s = true_sixteenth.sensor
    m, frames = _metered(flat_truth(albedo=0.5), true_sixteenth)
    assert m.result is not None and m.result.brackets == ()
    assert len(frames) == 28 and list(frames)[:2] == ["left_color", "right_color"]
    colour = frames["left_color"].astype(float) - s.black_level_dn
    scale = m.result.base_s / 0.04
    # The colour frame predicts the fringe peak: A + B = white at the base exposure.
    peak = np.max([frames[f"left_fringe_v_p16_s{k}"] for k in range(6)], axis=0) - s.black_level_dn
    ratio = np.median(peak) / np.median(colour[..., 1] * scale)
    assert 0.9 < ratio <= 1.0  # the projected fringe's contrast stays just below 1
    assert m.result.metered_fraction == pytest.approx(0.85, rel=1e-6)
    assert int(max(frames[n].max() for n in frames if "_fringe_" in n)) < s.max_dn


def test_a_dark_tile_gets_a_longer_exposure_and_a_bracket(true_sixteenth: Rig) -> None:
    s = true_sixteenth.sensor
    m, frames = _metered(flat_truth(albedo=0.01), true_sixteenth)
    assert m.result is not None
    assert m.result.base_s == pytest.approx(0.04 * 8.0)  # capped at max_gain
    assert m.result.brackets == (8.0,) and m.result.dark_fraction > 0.9
    assert len(frames) == 52
    base = frames["left_fringe_h_p16_s0"].astype(float) - s.black_level_dn
    long = frames["left_fringe_h_p16_s0_x8"].astype(float) - s.black_level_dn
    assert np.median(long) / np.median(base) == pytest.approx(8.0, rel=0.02)
    spec = {sp.name: sp for sp in m.routine}
    assert spec["left_fringe_h_p16_s0_x8"].exposure_s == pytest.approx(8 * m.result.base_s)


def test_the_plan_marks_the_bracket_optional() -> None:
    routine, optional = planned_routine(
        PatternSet.paper(), (0.0, 90.0), "metered", ExposurePolicy()
    )
    assert len(routine) == 52 and len(optional) == 24
    assert all(n.endswith("_x8") for n in optional)
    fixed, none = planned_routine(PatternSet.paper(), (0.0, 90.0), "fixed", ExposurePolicy())
    assert len(fixed) == 28 and not none


def test_simulate_refuses_a_grid_that_would_meter_no_painting(tmp_path: Path) -> None:
    # A margin wider than half the painting: refused before anything is written.
    req = SimulationRequest(
        out=tmp_path / "scan",
        preset="sixteenth",
        painting="flat",
        size_mm=(180.0, 100.0),
        exposure_policy=ExposurePolicy(painting_margin_mm=60.0),
    )
    with pytest.raises(TilingError, match=r"painting_margin_mm.*tile r00_c00: camera left"):
        simulate_scan(req)
    assert not (tmp_path / "scan").exists()
