"""The twin and the real firmware (in simavr) answer the same script identically."""

from __future__ import annotations

import pytest

from edge.conformance.differential import Outcome, differences, run_script
from edge.conformance.dut import DeviceUnderTest, prepare
from edge.conformance.link import RawLink
from edge.emulator.simavr_device import SimavrDevice
from edge.emulator.twin import TwinDevice


async def _run(rig: TwinDevice | SimavrDevice, speed: float) -> list[Outcome]:
    link = RawLink(rig.port)
    await link.open()
    try:
        dut = DeviceUnderTest(link, rig, speed, rig.kind)
        await prepare(dut)
        return await run_script(dut)
    finally:
        await link.close()


@pytest.mark.simavr
@pytest.mark.timeout(300)
async def test_twin_and_firmware_give_the_same_replies_and_events(
    twin_rig: TwinDevice, simavr_rig: SimavrDevice, emulator_speeds: dict[str, float]
) -> None:
    """Every reply (kind, code, fields) and every event name/field agree."""
    twin = await _run(twin_rig, emulator_speeds["twin"])
    firmware = await _run(simavr_rig, emulator_speeds["simavr"])
    diff = differences(twin, firmware)
    assert not diff, "twin vs firmware:\n" + "\n".join(diff)
