"""Light dose per area, and the budget that stops a scan before it is exceeded."""

from __future__ import annotations

import pytest
from edge_test_helpers import MakeConfig, log_events

from edge.config import LightSection, PaintingSection
from edge.emulator.twin import TwinDevice
from edge.scan.dose import DoseMap
from edge.scan.session import run_scan


def test_an_interval_doses_exactly_the_cells_under_its_footprint() -> None:
    painting = PaintingSection(name="p", width_mm=100, height_mm=50, origin_x_mm=0, origin_y_mm=0)
    light = LightSection(led_lux=3600, led_footprint_mm=(40, 20), cell_mm=10)
    dose = DoseMap.empty(painting, light)
    dose.add("LED", 0.5, x_mm=20, y_mm=10, seconds=2.0)  # 1800 lx for 2 s = 1 lx·h
    assert dose.lux_h.shape == (5, 10)
    hit = dose.lux_h > 0
    assert hit[0:2, 0:4].all() and hit.sum() == 8  # cell centres 5..35 x 5..15 mm
    assert dose.max_lux_h == pytest.approx(1.0)
    assert dose.on_s["LED"] == 2.0
    dose.add("SHUT", 1.0, 20, 10, 5.0)  # a camera line is not light on the painting
    assert dose.max_lux_h == pytest.approx(1.0)


async def test_budget_stops_the_scan_before_it_is_exceeded(
    twin: TwinDevice, make_config: MakeConfig
) -> None:
    # Fixed exposure: a tile lights its area for >= 2.5 lx·h (projector 1000 lx for >= 9 s);
    # on a 3 x 3 grid up to six tiles light the same cell, so the scan would pass 15 lx·h.
    extra = '[light]\nbudget_lux_h = 7.0\n[capture]\nfringe_exposure = "fixed"'
    _, cfg, plan = make_config(twin.port, width=430, height=240, extra=extra)
    result = await run_scan(plan, resume=False, install_signals=False)
    assert result.outcome == "paused" and "light budget" in result.reason
    assert result.dose is not None and 0 < result.dose.max_lux_h <= 7.0
    assert 0 < result.done < result.total
    assert any(e["event"] == "scan_end" for e in log_events(cfg.output.folder))


async def test_a_metered_tiles_fringes_are_checked_against_the_budget_once_metered(
    twin: TwinDevice, make_config: MakeConfig
) -> None:
    # Metered (the default): the flat painting's tiles are bracketed (x 8), about 30 s of
    # projector light each (> 8 lx·h); the fringes are checked once the meter knows them.
    _, cfg, plan = make_config(
        twin.port, width=430, height=240, extra="[light]\nbudget_lux_h = 20.0"
    )
    result = await run_scan(plan, resume=False, install_signals=False)
    assert result.outcome == "paused" and "light budget: the fringes of tile" in result.reason
    assert result.dose is not None and 0 < result.dose.max_lux_h <= 20.0
    assert 0 < result.done < result.total
    metered = [e for e in log_events(cfg.output.folder) if e["event"] == "tile_metered"]
    assert len(metered) == result.done + 1  # the tile that stopped was metered, not exposed
