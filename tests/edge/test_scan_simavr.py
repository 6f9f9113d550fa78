"""One tile against the real firmware under simavr (SIMULATED board, real firmware)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from edge_test_helpers import MakeConfig, assert_complete

from edge.emulator.simavr_device import SimavrDevice, default_elf, default_harness
from edge.scan.session import run_scan

pytestmark = [pytest.mark.simavr, pytest.mark.timeout(120)]
SPEED = 4.0


@pytest.fixture
def firmware() -> Iterator[SimavrDevice]:
    """The firmware ELF at 4x, carriage near its switches (short homing)."""
    if not (default_elf().is_file() and default_harness().is_file()):
        pytest.fail(
            "firmware or harness not built: run `make -C firmware` and `make -C firmware/sim`"
        )
    with SimavrDevice(speed=SPEED, start_x_um=3000, start_y_um=3000) as dev:
        yield dev


async def test_one_tile_scan_on_the_real_firmware(
    firmware: SimavrDevice, make_config: MakeConfig
) -> None:
    _, cfg, plan = make_config(firmware.port, width=150, height=90, time_scale=SPEED)
    assert cfg.device.time_scale == SPEED and len(plan.grid.tiles) == 1
    result = await run_scan(plan, resume=False, install_signals=False)
    assert result.outcome == "finished", result.reason
    assert_complete(cfg.output.folder, plan)
    truth = firmware.lights()
    for src in ("LED", "PROJ"):
        true_s = sum(i.duration_us(truth.now_us) for i in truth.of(src)) / 1e6
        assert result.dose is not None
        assert result.dose.on_s[src] == pytest.approx(true_s, abs=2e-3)
