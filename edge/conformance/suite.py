"""The ordered list of conformance checks and a runner that reports each result.

pytest parametrises over ``CHECKS`` (tests/conformance/); ``paintscan device
check`` runs ``run_checks`` and prints the results.
"""

from __future__ import annotations

import time
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass
from typing import Literal

from edge.conformance import checks_basic as basic
from edge.conformance import checks_safety as safety
from edge.conformance.dut import CheckFailedError, CheckSkippedError, DeviceUnderTest, prepare
from edge.conformance.link import LinkError

Check = Callable[[DeviceUnderTest], Awaitable[None]]

CHECKS: tuple[Check, ...] = (
    basic.check_handshake,
    basic.check_status_fields,
    basic.check_homing,
    basic.check_move_steps,
    basic.check_soft_limits,
    basic.check_bad_lines,
    basic.check_retry_cache,
    basic.check_busy,
    safety.check_polarizer,
    safety.check_gloss_sequence,
    safety.check_light_max_on,
    safety.check_realtime,
    safety.check_heartbeat_loss,
    safety.check_estop,
    basic.check_limit_hit,
    basic.check_reset_detection,
)


def check_name(check: Check) -> str:
    """Short name of a check: its function name without ``check_``."""
    return getattr(check, "__name__", "check").removeprefix("check_")


def check_summary(check: Check) -> str:
    """First line of the check's docstring."""
    return (check.__doc__ or "").strip().splitlines()[0] if check.__doc__ else ""


@dataclass(frozen=True)
class CheckResult:
    """Outcome of one check on one device."""

    name: str
    summary: str
    outcome: Literal["pass", "fail", "skip"]
    detail: str
    seconds: float


async def run_check(dut: DeviceUnderTest, check: Check) -> CheckResult:
    """Prepare the device, run one check and classify its outcome."""
    t0 = time.monotonic()
    outcome: Literal["pass", "fail", "skip"] = "pass"
    detail = ""
    try:
        await prepare(dut)
        await check(dut)
        if dut.link.bad_lines:
            outcome, detail = "fail", f"undecodable device lines: {dut.link.bad_lines[:3]!r}"
    except CheckSkippedError as exc:
        outcome, detail = "skip", str(exc)
    except (CheckFailedError, LinkError) as exc:
        outcome, detail = "fail", str(exc)
    dut.link.bad_lines.clear()
    return CheckResult(
        check_name(check), check_summary(check), outcome, detail, time.monotonic() - t0
    )


async def run_checks(
    dut: DeviceUnderTest,
    checks: Sequence[Check] = CHECKS,
    on_result: Callable[[CheckResult], None] | None = None,
) -> list[CheckResult]:
    """Run ``checks`` in order on one device."""
    results = []
    for check in checks:
        result = await run_check(dut, check)
        if on_result is not None:
            on_result(result)
        results.append(result)
    return results
