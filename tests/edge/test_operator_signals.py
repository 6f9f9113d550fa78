"""Pause, resume and abort from signals leave the rig safe and the archive consistent."""

from __future__ import annotations

import signal
import time
from pathlib import Path

import pytest
from edge_test_helpers import MakeConfig, assert_complete, log_events, start_scan

from edge.emulator.twin import TwinDevice

pytestmark = pytest.mark.timeout(120)


def _wait_event(folder: Path, event: str, n: int = 1, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while sum(e["event"] == event for e in log_events(folder)) < n:
        assert time.monotonic() < deadline, f"no {event} in time"
        time.sleep(0.02)


def test_pause_resume_then_abort_then_resume_completes(
    twin: TwinDevice, make_config: MakeConfig
) -> None:
    path, cfg, plan = make_config(twin.port, width=430, height=170)
    folder = cfg.output.folder
    proc = start_scan(path)
    try:
        _wait_event(folder, "tile_start", 2)
        proc.send_signal(signal.SIGUSR1)  # pause (as Ctrl-Z would)
        _wait_event(folder, "paused")
        time.sleep(0.3)
        # Paused: lights off and the carriage still.
        assert twin.lights().on_now() == ()
        a = twin.carriage()
        time.sleep(0.2)
        assert twin.carriage() == a
        proc.send_signal(signal.SIGUSR2)  # resume
        _wait_event(folder, "resumed")
        _wait_event(folder, "tile_done", 3)
        proc.send_signal(signal.SIGINT)  # abort (Ctrl-C)
        assert proc.wait(timeout=30) == 4
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert twin.lights().on_now() == ()
    end = [e for e in log_events(folder) if e["event"] == "scan_end"][-1]
    assert end["outcome"] == "aborted" and end["done"] < len(plan.grid.tiles)
    proc = start_scan(path, "--resume")
    assert proc.wait(timeout=60) == 0
    assert_complete(folder, plan)
