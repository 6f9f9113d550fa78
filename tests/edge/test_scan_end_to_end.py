"""End to end: a 3 x 3 scan of a SIMULATED painting against the twin passes check_archive."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from edge_test_helpers import MakeConfig, assert_complete, log_events

from edge.emulator.twin import TwinDevice
from edge.journal import Journal
from edge.scan.archive_setup import DOSE_NAME, JOURNAL_NAME
from edge.scan.session import run_scan

pytestmark = pytest.mark.timeout(120)


async def test_three_by_three_scan_passes_check_and_records_true_light_times(
    twin: TwinDevice, make_config: MakeConfig
) -> None:
    _, cfg, plan = make_config(twin.port, width=430, height=240)
    assert (plan.grid.cols, plan.grid.rows) == (3, 3)
    result = await run_scan(plan, resume=False, install_signals=False)
    assert result.outcome == "finished", result.reason
    folder = cfg.output.folder
    assert_complete(folder, plan)
    with Journal(folder / JOURNAL_NAME) as j:
        rows = j.tiles()
        assert [r.state for r in rows] == ["done"] * 9
        assert [r.attempts for r in rows] == [1] * 9
    # Light-on time from the firmware's events equals the twin's own record of its lights.
    truth = twin.lights()
    for src in ("LED", "PROJ"):
        true_s = sum(i.duration_us(truth.now_us) for i in truth.of(src)) / 1e6
        assert result.dose is not None
        assert result.dose.on_s[src] == pytest.approx(true_s, abs=1e-3)
    dose = json.loads((folder / DOSE_NAME).read_text())
    assert dose["unit"] == "lux_hours" and dose["max_lux_h"] > 0
    assert len(dose["rows_top_to_bottom"]) == 24  # 240 mm in 10 mm cells
    events = [e["event"] for e in log_events(folder)]
    assert events.count("tile_done") == 9 and events[-1] == "scan_end"
    # Every tile's record holds its exposures, in firmware time order.
    rec = json.loads((folder / "tiles" / "r01_c01" / "tile.json").read_text())
    starts = [e for e in rec["capture"]["events"] if e["kind"] == "exposure_start"]
    assert len(starts) == len(plan.routine)
    assert rec["capture"]["stage_reported_mm"] == pytest.approx(
        rec["capture"]["stage_commanded_mm"], abs=0.0125
    )


async def test_new_scan_refuses_a_folder_that_holds_one(
    twin: TwinDevice, make_config: MakeConfig, tmp_path: Path
) -> None:
    from edge.scan.errors import ScanSetupError

    _, _, plan = make_config(twin.port, width=150, height=90)
    result = await run_scan(plan, resume=False, install_signals=False)
    assert result.outcome == "finished"
    with pytest.raises(ScanSetupError, match="--resume"):
        await run_scan(plan, resume=False, install_signals=False)
    # A resume of a finished scan has nothing left to do and stays complete.
    again = await run_scan(plan, resume=True, install_signals=False)
    assert again.outcome == "finished" and again.done == again.total == 1
