"""Gphoto2Camera's session handling, against a SIMULATED worker (no camera is attached here)."""

from __future__ import annotations

import asyncio
import contextlib
import sys
from collections.abc import AsyncIterator
from pathlib import Path

import numpy as np
import pytest
import tifffile

from edge.hardware.gphoto2_camera import Gphoto2Camera
from edge.hardware.interfaces import CameraFailed, CameraTimeout, ShutterWindow
from processing.virtual_rig.routine import FrameSpec

WORKER = Path(__file__).with_name("simulated_gphoto2_worker.py")
WINDOW = ShutterWindow(boot=1, t0_us=0, t1_us=40_000)


def _spec(name: str) -> FrameSpec:
    return FrameSpec(name=name, camera="left", kind="color")


def _camera(tmp_path: Path, *fault: str, timeout_s: float = 10.0) -> tuple[Gphoto2Camera, Path]:
    card = tmp_path / "card"
    card.mkdir(exist_ok=True)
    cmd = [sys.executable, str(WORKER), "--card", str(card), *fault]
    cam = Gphoto2Camera(
        "left", "usb:001,004", timeout_s=timeout_s, workdir=tmp_path / "work", worker_command=cmd
    )
    return cam, card


@contextlib.asynccontextmanager
async def _session(tmp_path: Path, *fault: str) -> AsyncIterator[tuple[Gphoto2Camera, Path]]:
    """A camera on a SIMULATED card, reset (its session killed) however the test ends."""
    cam, card = _camera(tmp_path, *fault)
    try:
        yield cam, card
    finally:
        await cam.reset()


def _expose(card: Path, k: int) -> np.ndarray:
    """A SIMULATED exposure: the camera writes frame k onto its card."""
    img = np.full((4, 6, 3), 1000 + k, np.uint16)
    tmp = card / f".DSC_{k:04d}.tif"
    tifffile.imwrite(tmp, img)
    tmp.rename(card / f"DSC_{k:04d}.tif")  # whole files only, as a card shows them
    return img


async def _download(cam: Gphoto2Camera, name: str, within_s: float = 10.0):  # type: ignore[no-untyped-def]
    async with asyncio.timeout(within_s):
        return await cam.download(_spec(name), WINDOW)


def test_frames_arrive_in_exposure_order_through_one_session(tmp_path: Path) -> None:
    async def run() -> None:
        async with _session(tmp_path) as (cam, card):
            for k in range(3):  # armed back to back, as the runner queues frames
                await cam.arm(_spec(f"f{k}"))
            pid = cam.worker_pid
            sent = [_expose(card, k) for k in range(3)]
            got = [await _download(cam, f"f{k}") for k in range(3)]
            assert [g.spec.name for g in got] == ["f0", "f1", "f2"]
            for g, s in zip(got, sent, strict=True):
                np.testing.assert_array_equal(g.image, s)
            assert cam.worker_pid == pid  # one camera session, not one per frame
            assert not list((tmp_path / "work").rglob("*.tif"))  # downloaded files removed

    asyncio.run(run())


def test_one_arm_serves_a_whole_gloss_sequence(tmp_path: Path) -> None:
    async def run() -> None:
        async with _session(tmp_path) as (cam, card):
            await cam.arm(_spec("gloss_pol0"))  # the runner arms once per SEQ RUN
            a, b = _expose(card, 0), _expose(card, 1)
            np.testing.assert_array_equal((await _download(cam, "gloss_pol0")).image, a)
            np.testing.assert_array_equal((await _download(cam, "gloss_pol90")).image, b)

    asyncio.run(run())


def test_a_camera_that_does_not_open_names_its_port_and_reason(tmp_path: Path) -> None:
    async def run() -> None:
        cam, _ = _camera(tmp_path, "--open-error", "Could not claim the USB device")
        with pytest.raises(CameraFailed, match=r"usb:001,004.*Could not claim the USB device"):
            await cam.arm(_spec("f0"))
        assert cam.worker_pid is None

    asyncio.run(run())


def test_a_session_that_dies_fails_its_downloads_with_the_reason(tmp_path: Path) -> None:
    async def run() -> None:
        async with _session(tmp_path, "--die-after", "1") as (cam, card):
            await cam.arm(_spec("f0"))
            _expose(card, 0), _expose(card, 1)
            await _download(cam, "f0")
            for name in ("f1", "f2"):  # every later frame fails the same way, at once
                with pytest.raises(CameraFailed, match=r"left \(usb:001,004\).*PTP I/O error"):
                    await _download(cam, name)

    asyncio.run(run())


def test_reset_kills_a_hung_session_and_the_next_arm_opens_a_new_one(tmp_path: Path) -> None:
    async def run() -> None:
        cam, card = _camera(tmp_path, "--hang-after", "0")
        await cam.arm(_spec("f0"))
        hung = cam._proc
        _expose(card, 0)
        with pytest.raises(TimeoutError):  # the runner's clock ends the wait
            await _download(cam, "f0", within_s=0.5)
        await cam.reset()
        assert hung is not None and hung.returncode is not None  # killed, though it ignored stdin
        healthy, card2 = _camera(tmp_path)
        cam._command = healthy._command  # the same camera, now answering again
        await cam.arm(_spec("f1"))
        assert cam.worker_pid not in (None, hung.pid)
        img = _expose(card2, 1)
        np.testing.assert_array_equal((await _download(cam, "f1")).image, img)
        await cam.reset()

    asyncio.run(run())


def test_the_worker_ends_when_the_service_closes_its_stdin(tmp_path: Path) -> None:
    async def run() -> None:
        cam, _ = _camera(tmp_path)
        await cam.arm(_spec("f0"))
        proc = cam._proc
        assert proc is not None and proc.stdin is not None
        proc.stdin.close()
        async with asyncio.timeout(10):
            assert await proc.wait() == 0  # left by itself, before any kill
        await cam.reset()

    asyncio.run(run())


def test_an_unreadable_camera_file_is_a_camera_failure_naming_it(tmp_path: Path) -> None:
    async def run() -> None:
        async with _session(tmp_path) as (cam, card):
            await cam.arm(_spec("f0"))
            (card / "DSC_0001.tif").write_bytes(b"not a tiff")
            with pytest.raises(CameraFailed, match=r"000001\.tif: unreadable camera file"):
                await _download(cam, "f0")

    asyncio.run(run())


def test_a_session_that_never_says_ready_times_out(tmp_path: Path) -> None:
    async def run() -> None:
        card = tmp_path / "card"
        card.mkdir()
        cmd = [sys.executable, "-c", "import time; time.sleep(60)"]
        cam = Gphoto2Camera(
            "gloss", "usb:002,001", timeout_s=0.5, workdir=tmp_path, worker_command=cmd
        )
        with pytest.raises(CameraTimeout, match=r"gloss \(usb:002,001\): not open within 0.5 s"):
            await cam.arm(_spec("f0"))
        assert cam.worker_pid is None

    asyncio.run(run())
