"""Fixtures for the simavr harness tests: harness instances and a serial terminal.

The harness tests run against ``firmware/sim/build/testprog.elf``, the
harness's own AVR program (built by ``make -C firmware/sim``), so that the
harness is checked on its own; ``test_sim_firmware.py`` runs the real
firmware. Everything they read back is simulated hardware.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from edge.emulator.simavr_device import SimavrDevice, default_harness, harness_testprog_elf

from .serial_terminal import Terminal, open_terminal


@pytest.fixture(scope="session")
def harness_built() -> None:
    """Fail clearly when the harness or its test program has not been built."""
    for path in (default_harness(), harness_testprog_elf()):
        if not path.is_file():
            pytest.fail(f"{path} missing: run `make -C firmware/sim`")


@pytest.fixture
def testprog(harness_built: None) -> Iterator[SimavrDevice]:
    """A harness running the test program, carriage at its default start."""
    with SimavrDevice(elf=harness_testprog_elf()) as dev:
        yield dev


@pytest.fixture
def term(testprog: SimavrDevice) -> Iterator[Terminal]:
    """A terminal on the ``testprog`` fixture's pty."""
    t = open_terminal(testprog)
    yield t
    t.close()
