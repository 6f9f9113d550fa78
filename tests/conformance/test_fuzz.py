"""Fuzzing running devices with random and mutated lines (stop-and-wait)."""

from __future__ import annotations

import pytest

from edge.conformance.dut import DeviceUnderTest, prepare
from edge.conformance.fuzz import run_fuzz

FUZZ_LINES = 10_000


@pytest.mark.slow
@pytest.mark.timeout(200)
async def test_fuzz_lines_leave_device_sane(dut: DeviceUnderTest) -> None:
    """10^4 fuzz lines: one reply per line, the codec's verdicts, sane probes afterwards."""
    await prepare(dut)
    report = await run_fuzz(dut, lines=FUZZ_LINES, seed=2026)
    print(
        f"fuzz {dut.name}: {report.lines} lines, {report.replies} replies, "
        f"{report.verdict_checked} verdicts checked, codes {sorted(report.by_code.items())}"
    )
    assert report.lines == FUZZ_LINES
    assert report.verdict_checked > FUZZ_LINES // 2
    assert not dut.link.bad_lines, f"undecodable device lines: {dut.link.bad_lines[:3]}"
