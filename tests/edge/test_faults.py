"""Fault tests against the SIMULATED twin: each ends with a complete archive, every tile once.

kill -9 at random points, a serial disconnect with a power cycle, a board reset
mid-move, garbled bytes on the wire, a hung camera, and a full disk.
"""

from __future__ import annotations

import asyncio
import gc
import os
import random
import signal
import subprocess
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

import pytest
from edge_test_helpers import SPEED, MakeConfig, assert_complete, log_events, start_scan

from edge.emulator.twin import TwinDevice
from edge.journal import Journal
from edge.scan.archive_setup import JOURNAL_NAME
from edge.scan.runner import ScanResult
from edge.scan.session import run_scan

pytestmark = pytest.mark.timeout(150)


def _count(folder: Path, event: str) -> int:
    return sum(e["event"] == event for e in log_events(folder))


def _reached(folder: Path, event: str, n: int) -> bool:
    return _count(folder, event) >= n


async def _wait_for(
    predicate: Callable[[], bool],
    timeout: float = 60.0,
    *,
    scan: asyncio.Task[ScanResult] | None = None,
    folder: Path | None = None,
) -> None:
    """Poll ``predicate``; fail at once, with how it ended, if ``scan`` ends first.

    Without that, a scan that died at its start (its exception never
    retrieved) read as "condition not reached in time" after a minute.
    ``folder``: the scan's archive, whose last log events a timeout shows.
    """
    deadline = time.monotonic() + timeout
    while not predicate():
        if scan is not None and scan.done():
            exc = None if scan.cancelled() else scan.exception()
            if exc is not None:
                raise AssertionError(f"the scan failed before the condition: {exc!r}") from exc
            end = "cancelled" if scan.cancelled() else scan.result()
            raise AssertionError(f"the scan ended before the condition: {end}")
        if time.monotonic() > deadline:
            last = [] if folder is None else [e["event"] for e in log_events(folder)[-8:]]
            raise AssertionError(f"condition not reached in time; last events: {last}")
        await asyncio.sleep(0.02)


def _attempts_match_records(folder: Path) -> None:
    """tile.json's attempt is the journal's last attempt: no tile was written twice."""
    import json

    with Journal(folder / JOURNAL_NAME) as j:
        for row in j.tiles():
            assert row.state == "done"
            rec = json.loads((folder / "tiles" / row.tile_id / "tile.json").read_text())
            assert rec["capture"]["attempt"] == row.attempts, row


async def test_kill9_at_three_random_points_then_resume(
    twin: TwinDevice, make_config: MakeConfig
) -> None:
    path, cfg, plan = make_config(twin.port, width=430, height=170)
    folder = cfg.output.folder
    rng = random.Random(20261214)
    kills = []
    for k in range(3):
        proc = start_scan(path, *(["--resume"] if k else []))
        started = _count(folder, "tile_start")
        target = started + rng.randint(1, 2)
        try:
            await _wait_for(partial(_reached, folder, "tile_start", target), timeout=60)
            await asyncio.sleep(rng.uniform(0.0, 0.6))
        finally:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
        kills.append(_count(folder, "tile_done"))
    result = await run_scan(plan, resume=True, install_signals=False)
    assert result.outcome == "finished", result.reason
    assert_complete(folder, plan)
    _attempts_match_records(folder)
    assert kills[-1] < len(plan.grid.tiles), "the kills must land before the scan ended"


def _tiles_midway(partial: Path, n_frames: int) -> list[Path]:
    """Tile folders in ``.partial`` holding some of their frames and no tile.json."""
    if not partial.is_dir():
        return []
    found = []
    for d in partial.iterdir():
        k = len(list(d.glob("*.tiff")))
        if 0 < k < n_frames and not (d / "tile.json").exists():
            found.append(d)
    return found


async def test_kill9_between_frames_of_a_tile_leaves_no_tile_and_resume_retakes_it(
    twin: TwinDevice, make_config: MakeConfig
) -> None:
    path, cfg, plan = make_config(twin.port)
    folder = cfg.output.folder
    partial = folder / "tiles" / ".partial"
    n = len(plan.routine)
    proc = start_scan(path)
    try:
        # Frames stream into the tile's folder as they download: stop the scan once one
        # tile holds at most half of them, look at the disk as it is, then kill it.
        await _wait_for(
            lambda: any(len(list(d.glob("*.tiff"))) <= n // 2 for d in _tiles_midway(partial, n))
        )
        proc.send_signal(signal.SIGSTOP)
        midway = _tiles_midway(partial, n)
        assert midway, "the stop must land between two frames of a tile"
        cut = {d.name.split(".")[0]: len(list(d.glob("*.tiff"))) for d in midway}
        for tile_id in cut:
            assert not (folder / "tiles" / tile_id).exists()
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    with Journal(folder / JOURNAL_NAME) as j:
        states = {row.tile_id: row for row in j.tiles()}
    for tile_id in cut:
        assert states[tile_id].state == "capturing"
        assert not (folder / "tiles" / tile_id).exists()
    result = await run_scan(plan, resume=True, install_signals=False)
    assert result.outcome == "finished", result.reason
    assert_complete(folder, plan)  # the cut tiles' folders are gone from .partial
    _attempts_match_records(folder)
    with Journal(folder / JOURNAL_NAME) as j:
        again = {row.tile_id: row.attempts for row in j.tiles()}
    for tile_id in cut:
        assert again[tile_id] == states[tile_id].attempts + 1, (tile_id, cut)


async def test_serial_disconnect_and_power_cycle_reconnects_and_rehomes(
    tmp_path: Path, make_config: MakeConfig
) -> None:
    work = tmp_path / "twin-pc"
    work.mkdir()
    first = TwinDevice(speed=SPEED, workdir=work).__enter__()
    _, cfg, plan = make_config(first.port, width=300, height=170)
    folder = cfg.output.folder
    scan = asyncio.create_task(run_scan(plan, resume=False, install_signals=False))
    second = None
    try:
        await _wait_for(lambda: _count(folder, "tile_done") >= 1, scan=scan, folder=folder)
        first.__exit__()  # the link goes away: the pty closes
        await asyncio.sleep(0.5)
        second = TwinDevice(speed=SPEED, workdir=work).__enter__()  # powered up again
        result = await asyncio.wait_for(scan, 90)
    finally:
        if second is not None:
            second.__exit__()
    assert result.outcome == "finished", result.reason
    assert_complete(folder, plan)
    events = [e["event"] for e in log_events(folder)]
    assert "reconnecting" in events and "device_rebooted" in events
    assert events.count("homing") >= 2


async def test_board_reset_mid_move_is_detected_and_the_tile_retaken(
    twin: TwinDevice, make_config: MakeConfig
) -> None:
    _, cfg, plan = make_config(twin.port, width=300, height=170)
    folder = cfg.output.folder
    scan = asyncio.create_task(run_scan(plan, resume=False, install_signals=False))
    await _wait_for(lambda: _count(folder, "tile_done") >= 1, scan=scan, folder=folder)
    moving = False
    deadline = time.monotonic() + 30
    while not moving and time.monotonic() < deadline:
        a = twin.carriage()
        await asyncio.sleep(0.005)
        b = twin.carriage()
        moving = abs(a.x_um - b.x_um) + abs(a.y_um - b.y_um) > 50
    assert moving, "never caught the carriage moving"
    twin.reset()
    result = await asyncio.wait_for(scan, 90)
    assert result.outcome == "finished", result.reason
    assert_complete(folder, plan)
    log = log_events(folder)
    assert any(e["event"] == "device_rebooted" for e in log)
    assert sum(e["event"] == "homing" for e in log) >= 2
    assert any(e["event"] == "attempt_failed" and "Rebooted" in e["reason"] for e in log)
    _attempts_match_records(folder)


async def test_garbled_bytes_on_the_wire_are_survived(
    twin: TwinDevice, make_config: MakeConfig
) -> None:
    _, cfg, plan = make_config(twin.port, width=300, height=170)
    twin.fault(garble=0.0015, seed=7)
    result = await run_scan(plan, resume=False, install_signals=False)
    twin.fault(garble=0.0)
    assert result.outcome == "finished", result.reason
    assert_complete(cfg.output.folder, plan)
    library = [e for e in log_events(cfg.output.folder) if e["event"] == "library"]
    assert any("garbled" in e["message"] or "retransmit" in e["message"] for e in library)


async def test_camera_that_hangs_is_timed_out_and_the_tile_retaken(
    twin: TwinDevice, make_config: MakeConfig
) -> None:
    # The 20th download (the second tile) never comes: a wedged camera.
    _, cfg, plan = make_config(
        twin.port,
        camera_timeout_s=2.0,
        cameras='[cameras.faults]\nhang_on_download = 20\ncamera = "left"',
    )
    assert cfg.cameras.faults.hang_on_download == 20
    result = await run_scan(plan, resume=False, install_signals=False)
    assert result.outcome == "finished", result.reason
    assert_complete(plan.config.output.folder, plan)
    failed = [e for e in log_events(plan.config.output.folder) if e["event"] == "attempt_failed"]
    assert len(failed) == 1 and "CameraTimeout" in failed[0]["reason"]
    _attempts_match_records(plan.config.output.folder)


async def test_frames_queued_behind_a_slow_camera_are_not_timed_out_for_waiting(
    twin: TwinDevice, make_config: MakeConfig
) -> None:
    # A camera sends one frame at a time: at 0.004 MB/s (the ratio of a D800E's
    # 72 MB frames at 20 MB/s, scaled to the tiny preset) the left camera's 13
    # frames of a tile take 13 x 0.25 s, over 3 s in all, though each one
    # arrives within 0.3 s of the one before (0.7 s for the larger gloss frames).
    # The timeout is about the camera's own delay: 2.5 s passes, without retries.
    _, cfg, plan = make_config(
        twin.port, width=120, height=100, camera_timeout_s=2.5, cameras="download_mb_s = 0.004"
    )
    assert len(plan.grid.tiles) == 1
    result = await run_scan(plan, resume=False, install_signals=False)
    assert result.outcome == "finished", result.reason
    assert_complete(cfg.output.folder, plan)
    failed = [e for e in log_events(cfg.output.folder) if e["event"] == "attempt_failed"]
    assert failed == []


def _mount_tmpfs(where: Path, size: str) -> bool:
    where.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0:
        return False
    args = ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)]
    r = subprocess.run(args, capture_output=True, check=False)
    return r.returncode == 0


async def test_disk_filling_up_pauses_cleanly_then_resumes(
    twin: TwinDevice, make_config: MakeConfig, tmp_path: Path
) -> None:
    mnt = tmp_path / "small-disk"
    if not _mount_tmpfs(mnt, "24m"):
        pytest.skip("needs root to mount a 24 MB tmpfs (no other way to fill a disk safely)")
    try:
        _, cfg, plan = make_config(
            twin.port, width=430, height=170, folder=mnt / "scan", output="reserve_tiles = 0"
        )
        folder = cfg.output.folder
        unretrieved: list[str] = []  # "Task exception was never retrieved" and the like
        asyncio.get_running_loop().set_exception_handler(
            lambda _, ctx: unretrieved.append(str(ctx.get("message")))
        )
        scan = asyncio.create_task(run_scan(plan, resume=False, install_signals=False))
        await _wait_for(lambda: _count(folder, "tile_done") >= 2, scan=scan, folder=folder)
        filler = mnt / "filler.bin"
        with filler.open("wb") as f:  # fill the disk to the last block
            try:
                while True:
                    f.write(b"\0" * (1 << 16))
                    f.flush()
            except OSError:
                pass
        result = await asyncio.wait_for(scan, 60)
        assert result.outcome == "paused", result.reason
        assert "disk full" in result.reason or "full" in result.reason
        # Nothing of the scan is left behind: the next tile's stream, already writing when
        # the pause came, was given up, not left to write unowned (and fail unseen).
        left = {getattr(t.get_coro(), "__qualname__", "") for t in asyncio.all_tasks()}
        assert not left & {"TileStream._run", "_download"}, left
        gc.collect()
        assert unretrieved == []
        assert twin.lights().on_now() == ()  # the rig was left safe
        filler.unlink()
        again = await run_scan(plan, resume=True, install_signals=False)
        assert again.outcome == "finished", again.reason
        assert_complete(folder, plan)
        _attempts_match_records(folder)
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


async def test_estop_pauses_with_the_rig_safe_and_resume_rehomes(
    twin: TwinDevice, make_config: MakeConfig
) -> None:
    _, cfg, plan = make_config(twin.port, width=300, height=170)
    folder = cfg.output.folder
    scan = asyncio.create_task(run_scan(plan, resume=False, install_signals=False))
    await _wait_for(lambda: _count(folder, "tile_done") >= 1, scan=scan, folder=folder)
    twin.estop(True)
    result = await asyncio.wait_for(scan, 60)
    assert result.outcome == "paused" and "e-stop" in result.reason, result.reason
    assert twin.lights().on_now() == ()
    # Still pressed: a resume refuses to clear it.
    held = await run_scan(plan, resume=True, install_signals=False)
    assert held.outcome == "paused" and "still pressed" in held.reason
    twin.estop(False)
    again = await run_scan(plan, resume=True, install_signals=False)
    assert again.outcome == "finished", again.reason
    assert_complete(folder, plan)
    assert _count(folder, "homing") >= 2


async def test_device_that_stops_answering_is_reconnected(
    twin: TwinDevice, make_config: MakeConfig
) -> None:
    _, cfg, plan = make_config(twin.port, width=300, height=170)
    folder = cfg.output.folder
    scan = asyncio.create_task(run_scan(plan, resume=False, install_signals=False))
    await _wait_for(lambda: _count(folder, "tile_done") >= 1, scan=scan, folder=folder)
    twin.fault(hang=True)  # the board stops reading and answering (a wedged USB link)
    await _wait_for(
        lambda: _count(folder, "reconnecting") >= 1, timeout=30, scan=scan, folder=folder
    )
    twin.fault(hang=False)
    result = await asyncio.wait_for(scan, 90)
    assert result.outcome == "finished", result.reason
    assert_complete(folder, plan)
    failed = [e["reason"] for e in log_events(folder) if e["event"] == "attempt_failed"]
    assert any("Unresponsive" in r for r in failed)
