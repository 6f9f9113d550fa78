"""Fuzzing running devices with random and mutated lines (stop-and-wait).

The firmware in simavr is fuzzed on its own harness instance run unthrottled
(``speed=0``): the fuzz asserts on verdicts and state, never on timing, so
the simulated AVR may run as fast as the host allows.
"""

from __future__ import annotations

from collections.abc import AsyncIterator, Iterator

import pytest

from edge.conformance.dut import DeviceUnderTest, prepare
from edge.conformance.fuzz import run_fuzz
from edge.conformance.link import RawLink
from edge.emulator.control import RigControl
from edge.emulator.simavr_device import SimavrDevice, SimavrNotBuiltError
from edge.emulator.twin import TwinDevice

#: Lines per device: the issue asks for 10^4 against the firmware in simavr;
#: the twin shares the codec's splitter and parser, so fewer suffice there.
FUZZ_LINES = {"simavr": 10_000, "twin": 3_000}


@pytest.fixture(scope="module")
def unthrottled_simavr() -> Iterator[SimavrDevice]:
    """The firmware under simavr at full host speed."""
    try:
        dev = SimavrDevice(speed=0)
        dev.start()
    except SimavrNotBuiltError as exc:
        pytest.skip(f"simavr harness or firmware not built: {exc}")
    try:
        yield dev
    finally:
        dev.close()


@pytest.fixture(params=["twin", pytest.param("simavr", marks=pytest.mark.simavr)])
async def fuzz_dut(
    request: pytest.FixtureRequest, emulator_speeds: dict[str, float]
) -> AsyncIterator[DeviceUnderTest]:
    """The device to fuzz, with a fresh link."""
    rig: RigControl
    if request.param == "twin":
        twin: TwinDevice = request.getfixturevalue("twin_rig")
        rig, port, speed = twin, twin.port, emulator_speeds["twin"]
    else:
        sim: SimavrDevice = request.getfixturevalue("unthrottled_simavr")
        rig, port, speed = sim, sim.port, 1.0  # timeouts as if real time: generous
    link = RawLink(port)
    await link.open()
    try:
        yield DeviceUnderTest(link, rig, speed, str(request.param))
    finally:
        await link.close()


@pytest.mark.slow
@pytest.mark.timeout(400)
async def test_fuzz_lines_leave_device_sane(fuzz_dut: DeviceUnderTest) -> None:
    """10^4 fuzz lines (simavr): one reply per line, the codec's verdicts, sane probes after."""
    dut = fuzz_dut
    lines = FUZZ_LINES[dut.name]
    await prepare(dut)
    report = await run_fuzz(dut, lines=lines, seed=2026)
    print(
        f"fuzz {dut.name}: {report.lines} lines, {report.replies} replies, "
        f"{report.verdict_checked} verdicts checked, codes {sorted(report.by_code.items())}"
    )
    assert report.lines == lines
    assert report.verdict_checked > lines // 2
    assert not dut.link.bad_lines, f"undecodable device lines: {dut.link.bad_lines[:3]}"
