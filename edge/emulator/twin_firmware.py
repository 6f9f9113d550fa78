"""The twin firmware: input handling, request dispatch and the short requests.

``TwinFirmware`` behaves as PROTOCOL.md specifies for the Mega firmware. It
reads bytes through the codec's ``HostStreamSplitter`` (the same splitter
verdicts as the firmware), checks each line with ``parse_host_line``, and then
applies the state rules (retry memory, busy, alarm, hold) before running the
request. The hooks ``press_estop``, ``set_limit`` and ``reset`` are what the
control channel acts on.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable, Coroutine
from typing import Any, Literal

from edge.emulator.rig_model import RigModel
from edge.emulator.sim_clock import SimClock
from edge.emulator.twin_core import KEEPALIVE_S, Abort, BootState, RequestAbortedError, Running
from edge.emulator.twin_requests import TwinRequests, _mdeg
from edge.emulator.twin_state import BOARD, BUILD_ID, CAPS, FW_VERSION, BootRecord
from protocol.codec import (
    PROTOCOL_VERSION,
    REALTIME_BYTES,
    REALTIME_HOLD,
    REALTIME_RESUME,
    REALTIME_STATUS,
    REALTIME_STOP,
    HostLine,
    HostStreamSplitter,
    LineError,
    OverlongLine,
    RealtimeByte,
    parse_host_line,
)
from protocol.commands import ALARM_VERBS, CFG_KEYS, COMMANDS, is_long
from protocol.messages import Keepalive, Request

#: Requests refused with E8 while the device is held without a running request.
HOLD_REFUSED = frozenset({"HOME", "MOVE", "POL", "SHUT", "TRIG", "LED", "PROJ"})
DIST_MIN_UM, DIST_SPAN_UM, ADC_MAX = 200_000, 400_000, 1023


class TwinFirmware(TwinRequests):
    """The twin's firmware model (see module docstring)."""

    def __init__(self, *, rig: RigModel, clock: SimClock, send: Callable[[bytes], None]) -> None:
        super().__init__(rig=rig, clock=clock, send=send)
        self._splitter = HostStreamSplitter()
        self._discarding = False
        self._hb_task: asyncio.Task[None] | None = None
        self._hb_changed = asyncio.Event()

    # ------------------------------------------------------------ boot

    def boot(self, record: BootRecord) -> None:
        """Start (or restart) the firmware: RAM state to defaults, BOOT event."""
        self.clock.reboot()
        t = self.clock.now()
        zero = {n: self.rig.axis(n).step_at(t) for n in ("x", "y", "pol")}
        self.b = BootState(record=record, zero=zero)  # type: ignore[arg-type]
        self.running = None
        self.abort = None
        self.last_rx = t
        self._splitter = HostStreamSplitter()
        self._discarding = False
        self.event("BOOT", t, boot=record.boot, reset=record.reset_cause)
        if self.rig.estop_pressed:
            self.raise_alarm(1, t)
        self._hb_task = self.spawn(self._heartbeat_watch())

    async def reset(self, record: BootRecord) -> None:
        """Hard reset: everything stops where it is, outputs go low, then ``boot``."""
        t = self.clock.now()
        await self.cancel_tasks()
        self.hard_stop(t)
        self.cancel_light_timers()
        for src in ("LED", "PROJ", *(f"{k}{i}" for k in ("SHUT", "TRIG") for i in range(3))):
            self.rig.lights.set(src, 0, self.clock.emu_us(t))
        self.boot(record)

    # ------------------------------------------------------------ input

    def on_receive(self, data: bytes, overrun: bool) -> None:
        """Bytes from the UART; ``overrun`` means input was lost before they were read.

        As the firmware does (link.cpp): an overrun voids the half-received
        line and everything up to the next LF, which is answered ``err N0 E15``;
        real-time bytes still act, and Ctrl-X ends the discarding.
        """
        self.last_rx = self.clock.now()
        if overrun:
            self._splitter = HostStreamSplitter()
            self._discarding = True
        i = 0
        while self._discarding and i < len(data):
            b = data[i : i + 1]
            i += 1
            if b[0] in REALTIME_BYTES:
                self._realtime(b)
                self._discarding = b != REALTIME_STOP
            elif b == b"\n":
                self._discarding = False
                self.error(0, 15)
        for item in self._splitter.feed(data[i:]):
            if isinstance(item, RealtimeByte):
                self._realtime(item.byte)
            elif isinstance(item, OverlongLine):
                self.error(0, 2)
            elif isinstance(item, HostLine):
                self._line(item.line)

    def _realtime(self, byte: bytes) -> None:
        t = self.clock.now()
        if byte == REALTIME_STATUS:
            self.send_status()
        elif byte == REALTIME_HOLD:
            if self.b.alarm or self.b.hold:
                return
            self.b.held_levels = (self.b.led, self.b.proj)
            self.b.hold = True
            self.lights_off("HOLD", t)
            self.event("HOLD", t)
            self.wake()
        elif byte == REALTIME_RESUME:
            if not self.b.hold:
                return
            self.b.hold = False
            led, proj = self.b.held_levels
            self.set_led(led, "RESUME", t)
            self.set_proj(proj, "RESUME", t)
            self.event("RESUME", t)
            self.wake()
        elif byte == REALTIME_STOP:
            self._stop(t)

    def _stop(self, t: float) -> None:
        self.lights_off("STOP", t)
        self.b.hold = False
        self.signal_abort(Abort(12, decelerate=True))

    def _line(self, line: bytes) -> None:
        try:
            req = parse_host_line(line)
        except LineError as exc:
            self.error(exc.id, exc.code)
            return
        if req.id != 0 and self.b.retry is not None and self.b.retry[0] == req.id:
            self._send(self.b.retry[1])
            return
        run = self.running
        if run is not None:
            if req.id != 0 and req.id == run.id:
                self.keepalive()
            elif req.verb == "STOP":
                self._stop(self.clock.now())
                self.spawn(self._reply_after_stop(req.id, run))
            else:
                self.error(req.id, 8, remember=False)
            return
        if self.b.alarm and (
            req.verb not in ALARM_VERBS or (req.verb == "CFG" and req.arg("V") is not None)
        ):
            self.error(req.id, 9)
            return
        if self.b.hold and (req.verb in HOLD_REFUSED or (req.verb == "SEQ" and req.op == "RUN")):
            self.error(req.id, 8, remember=False)
            return
        if is_long(req.verb, req.args):
            self._start_long(req)
        else:
            self._short(req)

    async def _reply_after_stop(self, stop_id: int, run: Running) -> None:
        if run.task is not None:
            await asyncio.wait({run.task})
        self.reply(stop_id, {"state": self.state()})

    # ------------------------------------------------------------ short requests

    def _short(self, req: Request) -> None:
        t = self.clock.now()
        verb, rid = req.verb, req.id
        if verb == "HELLO":
            self.reply(
                rid,
                {
                    "fw": FW_VERSION,
                    "proto": PROTOCOL_VERSION,
                    "build": BUILD_ID,
                    "boot": self.b.record.boot,
                    "reset": self.b.record.reset_cause,
                    "board": BOARD,
                    "caps": CAPS,
                    "cmds": ",".join(COMMANDS),
                },
            )
        elif verb == "PING":
            self.reply(rid)
        elif verb == "STATUS":
            self.reply(rid, {"t": self.clock.boot_us(t), **self.status_fields()})
        elif verb == "LED":
            self.set_led(int(req.arg("L") or 0), "CMD", t)
            self.reply(rid, {"led": self.b.led})
        elif verb == "PROJ":
            self.set_proj(int(req.arg("ON") or 0), "CMD", t)
            self.reply(rid, {"proj": self.b.proj})
        elif verb == "DIST":
            self.reply(rid, self._distances())
        elif verb == "SEQ":
            self._seq_edit(req)
        elif verb == "CFG":
            key = CFG_KEYS[req.arg("K") or ""]
            value = req.arg("V")
            if value is not None:
                self.b.cfg[key.name] = int(value)
            self.reply(rid, {"k": key.name, "v": self.b.cfg[key.name]})
        elif verb == "HB":
            self.b.hb_ms = int(req.arg("T") or 0)
            self.last_rx = t
            self._hb_changed.set()
            self.reply(rid, {"t": self.b.hb_ms})
        elif verb == "CLEAR":
            if self.b.alarm:
                if self.rig.estop_pressed:
                    self.error(rid, 16)
                    return
                self.b.alarm = 0
                self.last_rx = t
                self._hb_changed.set()
            self.reply(rid, {"state": self.state()})
        elif verb == "STOP":
            self._stop(t)
            self.reply(rid, {"state": self.state()})
        else:  # a verb of the table that the twin does not know would be a twin bug
            raise AssertionError(f"twin has no handler for {verb}")

    def _distances(self) -> dict[str, object]:
        out: dict[str, object] = {}
        adcs = []
        for i, d in enumerate(self.rig.distance_um, start=1):
            # The sensor's 0-5 V output (saturating) in mV, then simavr's ADC
            # model: mV x 1023 / 5000, truncated, as the harness drives it.
            mv = round(min(1.0, max(0.0, (d - DIST_MIN_UM) / DIST_SPAN_UM)) * 5000)
            a = mv * ADC_MAX // 5000
            adcs.append(a)
            out[f"d{i}"] = DIST_MIN_UM + a * DIST_SPAN_UM // ADC_MAX
        out["a1"], out["a2"] = adcs
        return out

    def _seq_edit(self, req: Request) -> None:
        op = req.op or ""
        if op == "CLR":
            self.b.sequence.clear()
        else:
            if len(self.b.sequence) >= 24:
                self.error(req.id, 14)
                return
            self.b.sequence.append(req.args)
        self.reply(req.id, {"n": len(self.b.sequence)})

    # ------------------------------------------------------------ long requests

    def _start_long(self, req: Request) -> None:
        check = self._long_precheck(req)
        if check:
            self.error(req.id, check)
            return
        coro, state, progress = self._long_plan(req)
        run = Running(req.id, req.verb, state, progress)
        self.running = run
        self.abort = None
        run.task = self.spawn(self._run_long(run, coro))

    def _long_precheck(self, req: Request) -> int:
        """E-code that refuses the request before anything happens, or 0."""
        homed, cfg = self.b.homed, self.b.cfg
        if req.verb == "MOVE":
            for axis in ("X", "Y"):
                if req.arg(axis) is not None and axis not in homed:
                    return 10
            for axis, soft in (("X", "soft_x"), ("Y", "soft_y")):
                v = req.arg(axis)
                if v is not None and not 0 <= int(v) <= cfg[soft]:
                    return 11
        elif req.verb == "POL" and "P" not in homed:
            return 10
        elif req.verb in ("SHUT", "TRIG") and int(req.arg("D") or "100") > cfg["shut_max"]:
            return 6
        elif req.verb == "SEQ":
            steps = self.b.sequence
            if not steps:
                return 14
            for step in steps:
                args = dict(a.split("=", 1) for a in step[1:])
                if step[0] in ("SHUT", "TRIG") and int(args.get("D", "100")) > cfg["shut_max"]:
                    return 14
            if any(s[0] == "POL" for s in steps) and "P" not in homed:
                return 10
        return 0

    def _long_plan(
        self, req: Request
    ) -> tuple[Coroutine[Any, Any, dict[str, object]], str, Callable[[], dict[str, str]]]:
        def xy() -> dict[str, str]:
            return {"x": str(self.x_um()), "y": str(self.y_um())}

        def pol() -> dict[str, str]:
            return {"pol": str(self.pol_mdeg())}

        def none() -> dict[str, str]:
            return {}

        if req.verb == "HOME":
            return self.home(req.arg("AXES") or "XYP"), "HOMING", lambda: {**xy(), **pol()}
        if req.verb == "MOVE":
            x, y, f = (req.arg(k) for k in ("X", "Y", "F"))
            coro = self.move(_opt_int(x), _opt_int(y), _opt_int(f))
            return coro, "MOVING", xy
        if req.verb == "POL":
            return self._pol(_mdeg(req.arg("A") or "0")), "TURNING", pol
        if req.verb in ("SHUT", "TRIG"):
            mask, d = int(req.arg("C") or 0), int(req.arg("D") or "100")
            return self._exposure(mask, d, req.verb == "TRIG"), "EXPOSING", none
        return (
            self.run_sequence(req.id),
            "SEQUENCE",
            lambda: {"i": str(self.running.step_index if self.running else 0)},
        )

    async def _pol(self, mdeg: int) -> dict[str, object]:
        await self.turn_pol(mdeg)
        await self.hold_point()
        return {"pol": self.pol_mdeg()}

    async def _exposure(self, mask: int, d_ms: int, trigger: bool) -> dict[str, object]:
        t0 = self.clock.now()
        t1 = await self.expose(mask, d_ms, trigger=trigger, t0=t0)
        await self.hold_point()
        if trigger:
            return {"cam": mask}
        return {"cam": mask, "t0": self.clock.boot_us(t0), "t1": self.clock.boot_us(t1)}

    async def _run_long(self, run: Running, coro: Coroutine[Any, Any, dict[str, object]]) -> None:
        ka = self.spawn(self._keepalive_loop(run))
        try:
            fields = await coro
        except RequestAbortedError as exc:
            self._end_long(run)
            self.error(run.id, exc.code)
        else:
            self._end_long(run)
            self.reply(run.id, fields)
        finally:
            ka.cancel()

    def _end_long(self, run: Running) -> None:
        if self.running is run:
            self.running = None
            self.abort = None
            if run.verb in ("SHUT", "TRIG"):
                self.set_cams(shut=0, trig=0, t=self.clock.now())

    async def _keepalive_loop(self, run: Running) -> None:
        t = self.clock.now()
        while self.running is run:
            t += KEEPALIVE_S
            await self.clock.sleep_until(t)
            if self.running is run:
                fields = {"state": self.state(), **run.progress()}
                self.send(Keepalive(run.id, self.clock.boot_us(self.clock.now()), fields))

    # ------------------------------------------------------------ rig inputs

    async def _heartbeat_watch(self) -> None:
        """Raise A2 when HB is armed and no byte arrived for T ms (PROTOCOL.md 9)."""
        while True:
            self._hb_changed.clear()
            if self.b.hb_ms <= 0 or self.b.alarm:
                await self._hb_changed.wait()
                continue
            deadline = self.last_rx + self.b.hb_ms / 1000
            if self.clock.now() >= deadline:
                self.raise_alarm(2, deadline, hb=self.b.hb_ms)
                continue
            with contextlib.suppress(TimeoutError):  # bytes only move the deadline later
                await asyncio.wait_for(self._hb_changed.wait(), self.clock.real_delay(deadline))

    def press_estop(self, on: bool) -> None:
        """The e-stop input changed (control channel)."""
        was = self.rig.estop_pressed
        self.rig.estop_pressed = on
        if on and not was:
            self.raise_alarm(1, self.clock.now())

    def set_limit(self, axis: Literal["X", "Y"], closed: bool | None) -> None:
        """A min switch was forced (control channel): a homing seek stops, else A3."""
        t = self.clock.now()
        was = self.rig.limit_closed(axis, t)
        self.rig.forced_limit[axis] = closed
        if was or not self.rig.limit_closed(axis, t):
            return
        name: Literal["x", "y"] = "x" if axis == "X" else "y"
        ax = self.rig.axis(name)
        run = self.running
        if run is not None and run.verb == "HOME":
            if ax.run is not None and ax.run.direction < 0:
                ax.run.stop_after = float(ax.run.steps_done(t))  # the seek found its switch
                self.wake()
            return
        if self.position_steps(name, t) > 0:
            self.b.homed.discard(axis)
            self.raise_alarm(3, t, axis=axis)


def _opt_int(text: str | None) -> int | None:
    return None if text is None else int(text)
