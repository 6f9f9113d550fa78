"""``[device.emulator]``: start the Python twin (a SIMULATED controller) for this scan.

The twin runs in a child process that the kernel kills when the scan process
dies (``PR_SET_PDEATHSIG``), so a ``kill -9`` of the scan leaves no orphan.
Its boot counter lives in ``<workdir>/twin-state.json``, so a resumed scan sees
the same board (or a reboot, if the twin was restarted: a power cycle).
"""

from __future__ import annotations

import contextlib
import ctypes
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

from edge.config import EmulatorSection
from edge.scan.errors import ScanSetupError

PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    libc = ctypes.CDLL("libc.so.6", use_errno=True)
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


@contextlib.contextmanager
def running_twin(cfg: EmulatorSection, default_dir: Path) -> Iterator[str]:
    """Run the twin while the block runs; yields its pty path."""
    workdir = cfg.workdir or default_dir
    workdir.mkdir(parents=True, exist_ok=True)
    pty, ctl = workdir / "twin.pty", workdir / "twin.ctl"
    for stale in (pty, ctl):
        stale.unlink(missing_ok=True)
    args = [
        sys.executable,
        "-m",
        "edge.emulator.twin",
        "--pty",
        str(pty),
        "--control",
        str(ctl),
        "--state",
        str(workdir / "twin-state.json"),
        "--speed",
        str(cfg.speed),
    ]
    # preexec_fn runs before the scan starts any thread of its own.
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, preexec_fn=_die_with_parent)  # noqa: PLW1509
    try:
        deadline = time.monotonic() + 20.0
        while not (pty.exists() and ctl.exists()):
            if proc.poll() is not None or time.monotonic() > deadline:
                raise ScanSetupError(f"the twin did not start (exit {proc.poll()})")
            time.sleep(0.02)
        yield str(pty)
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
