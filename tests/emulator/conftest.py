"""A fresh twin per test: these tests break it on purpose."""

from __future__ import annotations

from collections.abc import AsyncIterator, Iterator

import pytest

from edge.conformance.dut import DeviceUnderTest
from edge.conformance.link import RawLink
from edge.emulator.twin import TwinDevice

SPEED = 10.0


@pytest.fixture
def twin() -> Iterator[TwinDevice]:
    """A twin at 10× speed whose carriage starts near the switches."""
    with TwinDevice(speed=SPEED, start_x_um=20_000, start_y_um=20_000, start_pol_deg=350) as t:
        yield t


@pytest.fixture
async def dut(twin: TwinDevice) -> AsyncIterator[DeviceUnderTest]:
    """The twin as a device under test, linked on this test's loop."""
    link = RawLink(twin.port)
    await link.open()
    try:
        yield DeviceUnderTest(link, twin, SPEED, "twin")
    finally:
        await link.close()
