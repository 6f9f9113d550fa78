"""The runner's link to the controller: connect, configure, home, reconnect, recover.

Policy (docs/edge.md): a lost or unresponsive link is reopened with the boot
counter seen before (``expected_boot``); a changed boot counter means the board
rebooted, so its position is lost and it is homed again before anything moves.
After connecting, a device found in ALARM A2 (the host's heartbeat was lost,
e.g. the previous scan process was killed) is cleared; A1 (e-stop) and A3
(hard limit) need a person, so the scan pauses. Every device setting the scan
relies on (``HB``, ``CFG``) is set again after each connect, since the board
forgets them at reset.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable
from dataclasses import dataclass

from edge.config import DeviceSection, RigSection
from edge.device import (
    ClientSettings,
    DeviceAlarm,
    DeviceClient,
    DeviceDisconnected,
    DeviceRebooted,
    DeviceStatus,
    DeviceUnresponsive,
)
from edge.device.events import Notice
from edge.hardware.interfaces import Controller
from edge.scan.errors import ScanPaused
from edge.scan.jsonlog import ScanLog
from protocol.messages import Keepalive, Reply, Status

LINK_ERRORS = (DeviceDisconnected, DeviceUnresponsive, OSError)


@dataclass
class LinkWaits:
    """Wall time spent waiting on the controller, s (for the overhead figures)."""

    device_s: float = 0.0


class DeviceLink:
    """One scan's connection to the controller on ``port``, kept alive across faults."""

    def __init__(
        self,
        port: str,
        cfg: DeviceSection,
        rig: RigSection,
        *,
        speed: float,
        limits_ms: dict[str, int],
        log: ScanLog,
        expected_boot: int | None,
    ) -> None:
        self.port, self.cfg, self.rig, self.speed = port, cfg, rig, speed
        self.limits_ms = limits_ms
        self.log = log
        self.boot = expected_boot
        self.client: DeviceClient | None = None
        self.waits = LinkWaits()
        self.reconnects = 0
        self.reboots = 0
        self.homes = 0
        self._listeners: list[Callable[[Notice], None]] = []
        self._removers: list[Callable[[], None]] = []

    def settings(self) -> ClientSettings:
        """Client timing: the heartbeat `?` stays well inside the device's ``HB T=``."""
        return ClientSettings(timeout_s=self.cfg.timeout_s, retries=self.cfg.retries)

    def heartbeat_ms(self) -> int:
        """``HB T=`` in device ms: at least 4 client heartbeats at the emulator's speed."""
        need = 4 * 0.5 * 1000 * self.speed
        return int(min(60_000, max(self.cfg.heartbeat_ms, need)))

    def add_listener(self, listener: Callable[[Notice], None]) -> None:
        """Receive every ev/al/st line, across reconnects."""
        self._listeners.append(listener)
        if self.client is not None:
            self._removers.append(self.client.add_listener(listener))

    # ------------------------------------------------------------ connecting

    async def connect(self) -> bool:
        """Open the link and bring the device to a known, homed, configured state.

        Returns True when the board had rebooted (so its position was lost).
        """
        rebooted = False
        last: Exception | None = None
        for attempt in range(self.cfg.reconnect_attempts + 1):
            if attempt:
                await asyncio.sleep(self.cfg.reconnect_wait_s)
            try:
                client = DeviceClient.open(self.port, self.settings(), expected_boot=self.boot)
                await client.__aenter__()
            except LINK_ERRORS as exc:
                last = exc
                continue
            try:
                try:
                    info = await client.connect()
                except DeviceRebooted as exc:
                    assert exc.info is not None
                    info, rebooted = exc.info, True
                    self.reboots += 1
                    self.log.write(
                        "device_rebooted", "warning", previous=exc.previous, boot=exc.boot
                    )
            except LINK_ERRORS as exc:
                last = exc
                await client.close()
                continue
            self.client = client
            self.boot = info.boot
            self._removers = [client.add_listener(f) for f in self._listeners]
            self.log.write(
                "device_connected",
                port=self.port,
                fw=info.fw,
                build=info.build,
                boot=info.boot,
                board=info.board,
                simulated=info.simulated,
            )
            await self._prepare(rebooted)
            return rebooted
        raise ScanPaused(f"device {self.port}: cannot connect ({last})")

    async def _prepare(self, rebooted: bool) -> None:
        st = await self.status_reply()
        if st.state == "ALARM":
            # Connecting is the operator's start or --resume: a released e-stop may be cleared.
            await self.clear_alarm(st, operator=True)
            rebooted = rebooted or st.alarm in (1, 3)  # steps may be lost: home again
        await self.request("HB", f"T={self.heartbeat_ms()}")
        r = self.rig
        for key, value in (
            ("VMAX", round(r.vmax_mm_s * 1000)),
            ("ACCEL", round(r.accel_mm_s2 * 1000)),
            ("SETTLE", r.settle_ms),
            *((k, v) for k, v in self.limits_ms.items()),
        ):
            await self.request("CFG", f"K={key}", f"V={value}")
        st = await self.status_reply()
        if rebooted or st.homed != "XYP":
            await self.home()

    async def clear_alarm(self, st: DeviceStatus, *, operator: bool = False) -> None:
        """Clear a heartbeat alarm; pause the scan for an e-stop or a hard limit.

        With ``operator`` (the scan is being started or resumed by a person), a
        released e-stop or a hard limit is cleared too; the caller re-homes.
        """
        what = {1: "e-stop pressed", 2: "host heartbeat lost", 3: "hard limit hit"}.get(
            st.alarm, f"alarm A{st.alarm}"
        )
        if st.alarm == 2 or (operator and not st.estop):
            self.log.write("alarm_cleared", "warning", alarm=f"A{st.alarm} {what}")
            await self.request("CLEAR")
            return
        held = " (the e-stop is still pressed)" if st.estop else ""
        raise ScanPaused(
            f"device in ALARM ({what}){held}: make the rig safe, then run paintscan scan --resume"
        )

    async def home(self) -> None:
        """Home all axes (X and Y together, then the polarizer)."""
        self.log.write("homing")
        await self.request("HOME")
        self.homes += 1

    async def reconnect(self, reason: str) -> bool:
        """Close the broken link and connect again; True when the board rebooted."""
        self.reconnects += 1
        self.log.write("reconnecting", "warning", reason=reason)
        await self.close()
        return await self.connect()

    async def recover_reboot(self) -> None:
        """After ``DeviceRebooted`` mid-request: HELLO, configure again, and home."""
        assert self.client is not None
        self.reboots += 1
        with contextlib.suppress(DeviceRebooted):
            info = await self.client.hello()
            self.boot = info.boot
        if self.client.info is not None:
            self.boot = self.client.info.boot
        self.log.write("device_rebooted", "warning", boot=self.boot)
        await self._prepare(True)

    async def close(self) -> None:
        """Close the link (the device keeps its state)."""
        for remove in self._removers:
            remove()
        self._removers = []
        if self.client is not None:
            with contextlib.suppress(*LINK_ERRORS):
                await self.client.close()
            self.client = None

    # ------------------------------------------------------------ requests

    def _client(self) -> Controller:
        if self.client is None:
            raise DeviceDisconnected(self.port, "not connected")
        return self.client

    async def request(
        self,
        verb: str,
        *args: str,
        on_progress: Callable[[Keepalive], None] | None = None,
    ) -> Reply:
        """One request; the wall time it takes counts as device time."""
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        try:
            return await self._client().request(verb, *args, on_progress=on_progress)
        finally:
            self.waits.device_s += loop.time() - t0

    async def realtime_status(self) -> Status:
        """The real-time ``?`` answer (carries the device clock)."""
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        try:
            return await self._client().status()
        finally:
            self.waits.device_s += loop.time() - t0

    async def status_reply(self) -> DeviceStatus:
        """``STATUS`` as a typed status."""
        return DeviceStatus.from_message(await self.request("STATUS"), port=self.port)

    async def stop_safely(self) -> DeviceStatus | None:
        """Ctrl-X (lights off, motion stops) and wait for IDLE; None if the link is gone."""
        if self.client is None:
            return None
        client: Controller = self.client
        try:
            await client.stop()
            for _ in range(50):
                st = DeviceStatus.from_message(await client.status(), port=self.port)
                if st.state in ("IDLE", "ALARM"):
                    return st
                await asyncio.sleep(0.05)
        except (*LINK_ERRORS, DeviceRebooted, DeviceAlarm):
            return None
        return None
