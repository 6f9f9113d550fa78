"""Devices under test: the twin, the firmware in simavr, and a real board (``--device``).

Each emulator runs once per session (a child process); every test opens its
own serial link on its own event loop. The simavr parametrisation is skipped
only when the harness or firmware is not built.
"""

from __future__ import annotations

from collections.abc import AsyncIterator, Iterator
from typing import Any

import pytest

from edge.conformance.dut import DeviceUnderTest
from edge.conformance.link import RawLink
from edge.emulator.control import RigControl
from edge.emulator.simavr_device import SimavrDevice, SimavrNotBuiltError
from edge.emulator.twin import TwinDevice

#: Simulated-time factors: the twin is pure Python and accelerates cleanly;
#: simavr paces the real AVR code to the wall clock (or runs slower).
TWIN_SPEED = 20.0
SIMAVR_SPEED = 1.0
#: Both start near the switches and the index so that homing is short.
START_X_UM, START_Y_UM, START_POL_DEG = 30_000.0, 25_000.0, 330.0

DEVICE_KINDS = (
    "twin",
    pytest.param("simavr", marks=pytest.mark.simavr),
    pytest.param("board", marks=pytest.mark.device),
)


@pytest.fixture(scope="session")
def emulator_speeds() -> dict[str, float]:
    """Simulated-time factor of each emulator, by kind."""
    return {"twin": TWIN_SPEED, "simavr": SIMAVR_SPEED}


@pytest.fixture(scope="session")
def twin_rig() -> Iterator[TwinDevice]:
    """The Python twin, accelerated."""
    with TwinDevice(
        speed=TWIN_SPEED, start_x_um=START_X_UM, start_y_um=START_Y_UM, start_pol_deg=START_POL_DEG
    ) as twin:
        yield twin


@pytest.fixture(scope="session")
def simavr_rig() -> Iterator[SimavrDevice]:
    """The real firmware ELF under simavr."""
    try:
        dev = SimavrDevice(
            speed=SIMAVR_SPEED,
            start_x_um=START_X_UM,
            start_y_um=START_Y_UM,
            start_pol_deg=START_POL_DEG,
        )
        dev.start()
    except SimavrNotBuiltError as exc:
        pytest.skip(f"simavr harness or firmware not built: {exc}")
    try:
        yield dev
    finally:
        dev.close()


@pytest.fixture(params=DEVICE_KINDS)
def device_kind(request: pytest.FixtureRequest) -> str:
    """Which device this test runs on."""
    return str(request.param)


@pytest.fixture
async def dut(device_kind: str, request: pytest.FixtureRequest) -> AsyncIterator[DeviceUnderTest]:
    """A device under test with a fresh link on this test's event loop."""
    rig: RigControl | None
    speed = 1.0
    if device_kind == "twin":
        twin: TwinDevice = request.getfixturevalue("twin_rig")
        rig, speed, port = twin, TWIN_SPEED, twin.port
    elif device_kind == "simavr":
        sim: SimavrDevice = request.getfixturevalue("simavr_rig")
        rig, speed, port = sim, SIMAVR_SPEED, sim.port
    else:
        board: Any = request.config.getoption("--device")
        if not board:
            pytest.skip("no real board given (--device PORT)")
        rig, port = None, str(board)
    link = RawLink(port)
    await link.open()
    try:
        yield DeviceUnderTest(link, rig, speed, device_kind)
    finally:
        await link.close()
