"""The conformance suite, with the same assertions for every device under test."""

from __future__ import annotations

import pytest

from edge.conformance.dut import CheckSkippedError, DeviceUnderTest, prepare
from edge.conformance.suite import CHECKS, Check, check_name


@pytest.mark.timeout(120)
@pytest.mark.parametrize("check", CHECKS, ids=[check_name(c) for c in CHECKS])
async def test_conformance(dut: DeviceUnderTest, check: Check) -> None:
    """Each check passes (or needs a rig that a real board lacks)."""
    await prepare(dut)
    try:
        await check(dut)
    except CheckSkippedError as exc:
        pytest.skip(str(exc))
    assert not dut.link.bad_lines, f"device sent undecodable lines: {dut.link.bad_lines[:3]}"
