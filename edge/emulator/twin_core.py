"""Core of the twin's firmware model: state, output, lights, alarms, interrupts.

``TwinCore`` holds what the firmware holds in RAM (state, believed position,
homed flags, light levels, config, retry memory, event counter) and the
primitives the request handlers build on. The request handlers themselves are
in ``twin_requests`` (long requests) and ``twin_firmware`` (dispatch and short
requests). Times are simulated emulator seconds (``SimClock.now()``); wire
timestamps are µs since the last boot.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable
from dataclasses import dataclass, field

from edge.emulator.rig_model import AxisName, RigModel
from edge.emulator.sim_clock import SimClock
from edge.emulator.twin_state import BootRecord, default_config
from protocol.codec import MAX_SEQ, encode_device_message
from protocol.messages import Alarm, DeviceMessage, Event, Keepalive, Reply, Status

POL_MDEG_PER_STEP = 37.5
LIGHT_SOURCES = ("LED", "PROJ", "CAM")
KEEPALIVE_S = 0.2


class RequestAbortedError(Exception):
    """A long request ends early with ``err N<id> E<code>``."""

    def __init__(self, code: int) -> None:
        super().__init__(f"E{code}")
        self.code = code


@dataclass
class Running:
    """The long request in progress."""

    id: int
    verb: str
    state: str  # HOMING, MOVING, TURNING, SEQUENCE or EXPOSING
    progress: Callable[[], dict[str, str]]
    task: asyncio.Task[None] | None = None
    step_index: int = 0


@dataclass
class Abort:
    """Why a running request must end: its E-code and whether motion decelerates."""

    code: int
    decelerate: bool


@dataclass
class BootState:
    """Everything that a reset returns to its boot value."""

    record: BootRecord
    cfg: dict[str, int] = field(default_factory=default_config)
    zero: dict[AxisName, int] = field(default_factory=dict)  # carriage step of position 0
    homed: set[str] = field(default_factory=set)
    led: int = 0
    proj: int = 0
    cam_shut: int = 0
    cam_trig: int = 0
    hb_ms: int = 0
    alarm: int = 0
    hold: bool = False
    held_levels: tuple[int, int] = (0, 0)
    seq_no: int = 0
    retry: tuple[int, bytes] | None = None
    sequence: list[tuple[str, ...]] = field(default_factory=list)


class TwinCore:
    """State and primitives of the twin firmware (see module docstring)."""

    def __init__(self, *, rig: RigModel, clock: SimClock, send: Callable[[bytes], None]) -> None:
        self.rig = rig
        self.clock = clock
        self._send = send
        self.b = BootState(record=BootRecord(0, "POR"))
        self.running: Running | None = None
        self.abort: Abort | None = None
        self.last_rx = 0.0
        self._wake = asyncio.Event()
        self._light_timers: dict[str, asyncio.TimerHandle] = {}
        self._tasks: set[asyncio.Task[None]] = set()

    # ------------------------------------------------------------ output

    def send(self, msg: DeviceMessage) -> bytes:
        """Encode and transmit one device line; return its bytes."""
        line = encode_device_message(msg)
        self._send(line)
        return line

    def event(self, name: str, t: float, **fields: object) -> None:
        """Send ``ev <seq> t=<µs> NAME k=v...`` stamped at emulator time ``t``."""
        self.send(Event(self._next_seq(), self.clock.boot_us(t), name, _strs(fields)))

    def _next_seq(self) -> int:
        self.b.seq_no = 1 if self.b.seq_no >= MAX_SEQ else self.b.seq_no + 1
        return self.b.seq_no

    def reply(self, id: int, fields: dict[str, object] | None = None) -> None:
        """Send and remember ``ok N<id> ...``."""
        self._final(Reply("ok", id, 0, _strs(fields or {})))

    def error(self, id: int, code: int, *, remember: bool = True) -> None:
        """Send ``err N<id> E<code>``; remembered for retries unless ``remember`` is False."""
        self._final(Reply("err", id, code, {}), remember=remember)

    def _final(self, reply: Reply, *, remember: bool = True) -> None:
        line = self.send(reply)
        if reply.id != 0 and remember:
            self.b.retry = (reply.id, line)

    def keepalive(self) -> None:
        """Send ``ka`` for the running request."""
        run = self.running
        if run is None:
            return
        fields = {"state": self.state(), **run.progress()}
        self.send(Keepalive(run.id, self.clock.boot_us(self.clock.now()), fields))

    # ------------------------------------------------------------ state

    def state(self) -> str:
        """The state word of PROTOCOL.md section 8."""
        if self.b.alarm:
            return "ALARM"
        if self.b.hold:
            return "HOLD"
        return self.running.state if self.running is not None else "IDLE"

    def position_steps(self, axis: AxisName, t: float | None = None) -> int:
        """The controller's belief: steps from its position 0."""
        t = self.clock.now() if t is None else t
        return self.rig.axis(axis).step_at(t) - self.b.zero.get(axis, 0)

    def x_um(self, t: float | None = None) -> int:
        """Believed X position, µm (rounded down)."""
        return _um(self.position_steps("x", t))

    def y_um(self, t: float | None = None) -> int:
        """Believed Y position, µm (rounded down)."""
        return _um(self.position_steps("y", t))

    def pol_mdeg(self, t: float | None = None) -> int:
        """Believed polarizer angle, mdeg (rounded down)."""
        return int(self.position_steps("pol", t) * 75 // 2)

    def homed_word(self) -> str:
        """The homed axes in XYP order, or ``-``."""
        return "".join(a for a in "XYP" if a in self.b.homed) or "-"

    def status_fields(self) -> dict[str, str]:
        """Status fields of PROTOCOL.md section 8, without ``t``."""
        return _strs(
            {
                "state": self.state(),
                "x": self.x_um(),
                "y": self.y_um(),
                "pol": self.pol_mdeg(),
                "homed": self.homed_word(),
                "led": self.b.led,
                "proj": self.b.proj,
                "cam": self.b.cam_shut,
                "estop": int(self.rig.estop_pressed),
                "alarm": self.b.alarm,
                "hb": self.b.hb_ms,
            }
        )

    def send_status(self) -> None:
        """Send one ``st`` line (the answer to ``?``)."""
        self.send(Status(self.clock.boot_us(self.clock.now()), self.status_fields()))

    # ------------------------------------------------------------ lights

    def set_led(self, level: int, why: str, t: float) -> None:
        """Set the LED panel's PWM level at ``t``; sends LIGHT if it changed."""
        self._set_light("LED", level, why, t)

    def set_proj(self, on: int, why: str, t: float) -> None:
        """Switch the projector output at ``t``; sends LIGHT if it changed."""
        self._set_light("PROJ", on, why, t)

    def _set_light(self, src: str, level: int, why: str, t: float) -> None:
        old = self.b.led if src == "LED" else self.b.proj
        if old == level:
            return
        if src == "LED":
            self.b.led = level
        else:
            self.b.proj = level
        self.rig.lights.set(src, level, self.clock.emu_us(t))
        self.event("LIGHT", t, src=src, level=level, why=why)
        if old == 0:
            key = "led_max" if src == "LED" else "proj_max"
            self._arm_light_timer(src, t + self.b.cfg[key] / 1000)
        elif level == 0:
            self._disarm_light_timer(src)

    def set_cams(self, *, shut: int, trig: int, t: float) -> None:
        """Set the shutter and trigger line masks at ``t`` (no event; callers report)."""
        was_on = bool(self.b.cam_shut or self.b.cam_trig)
        for bit in range(3):
            self.rig.lights.set(f"SHUT{bit}", (shut >> bit) & 1, self.clock.emu_us(t))
            self.rig.lights.set(f"TRIG{bit}", (trig >> bit) & 1, self.clock.emu_us(t))
        self.b.cam_shut, self.b.cam_trig = shut, trig
        now_on = bool(shut or trig)
        if now_on and not was_on:
            self._arm_light_timer("CAM", t + self.b.cfg["shut_max"] / 1000)
        elif was_on and not now_on:
            self._disarm_light_timer("CAM")

    def lights_off(self, why: str, t: float) -> None:
        """Force every light off at ``t``, reporting each change with ``why``."""
        self.set_led(0, why, t)
        self.set_proj(0, why, t)
        if self.b.cam_shut or self.b.cam_trig:
            self.set_cams(shut=0, trig=0, t=t)
            self.event("LIGHT", t, src="CAM", level=0, why=why)

    def _arm_light_timer(self, src: str, t_off: float) -> None:
        self._disarm_light_timer(src)
        loop = asyncio.get_running_loop()
        handle = loop.call_later(self.clock.real_delay(t_off), self._light_timeout, src, t_off)
        self._light_timers[src] = handle

    def _disarm_light_timer(self, src: str) -> None:
        handle = self._light_timers.pop(src, None)
        if handle is not None:
            handle.cancel()

    def _light_timeout(self, src: str, t_off: float) -> None:
        self._light_timers.pop(src, None)
        if src == "LED":
            self.set_led(0, "TIMEOUT", t_off)
        elif src == "PROJ":
            self.set_proj(0, "TIMEOUT", t_off)
        elif self.b.cam_shut or self.b.cam_trig:
            self.set_cams(shut=0, trig=0, t=t_off)
            self.event("LIGHT", t_off, src="CAM", level=0, why="TIMEOUT")

    def cancel_light_timers(self) -> None:
        """Cancel every max-on-time timer (at a reset)."""
        for src in list(self._light_timers):
            self._disarm_light_timer(src)

    # ------------------------------------------------------------ motion

    def hard_stop(self, t: float) -> None:
        """Stop every motor at ``t`` without deceleration (e-stop, limit, reset)."""
        for ax in (self.rig.x, self.rig.y, self.rig.pol):
            ax.settle(t)

    # ------------------------------------------------------------ alarms

    def raise_alarm(self, code: int, t: float, **fields: object) -> None:
        """Enter ALARM ``A<code>`` at ``t`` (PROTOCOL.md section 9)."""
        if self.b.alarm and not (code == 1 and self.b.alarm != 1):
            return
        self.b.alarm = code
        self.b.hold = False
        self.send(Alarm(self._next_seq(), self.clock.boot_us(t), code, _strs(fields)))
        if code == 1:
            self.hard_stop(t)
            self.b.homed.clear()
            self.lights_off("ESTOP", t)
            self.signal_abort(Abort(9, decelerate=False))
        elif code == 2:
            self.lights_off("HB", t)
            self.signal_abort(Abort(9, decelerate=True))
        else:
            self.hard_stop(t)
            self.lights_off("STOP", t)
            self.signal_abort(Abort(17, decelerate=False))

    # ------------------------------------------------------------ interrupts

    def signal_abort(self, abort: Abort) -> None:
        """Ask the running request to end (it replies with ``abort.code``)."""
        if self.running is not None and self.abort is None:
            self.abort = abort
        self.wake()

    def wake(self) -> None:
        """Wake a long request waiting in ``sleep_until`` or ``hold_point``."""
        self._wake.set()

    async def sleep_until(self, t: float | Callable[[], float], *, wake_on_hold: bool) -> bool:
        """Sleep until emulator time ``t``; False if woken early by an abort (or a hold).

        ``t`` may be a function, re-read after every ``wake`` (a seek cut short).
        """
        while True:
            if self.abort is not None or (wake_on_hold and self.b.hold):
                return False
            delay = self.clock.real_delay(t() if callable(t) else t)
            if delay <= 0:
                return True
            self._wake.clear()
            try:
                await asyncio.wait_for(self._wake.wait(), delay)
            except TimeoutError:
                return True

    async def hold_point(self) -> None:
        """Wait here while held; raise ``RequestAbortedError`` if the request must end."""
        while True:
            if self.abort is not None:
                raise RequestAbortedError(self.abort.code)
            if not self.b.hold:
                return
            self._wake.clear()
            await self._wake.wait()

    def spawn(self, coro: asyncio.Future[None] | object) -> asyncio.Task[None]:
        """Run a coroutine as a task of the twin, kept referenced until done."""
        task: asyncio.Task[None] = asyncio.ensure_future(coro)  # type: ignore[arg-type]
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        return task

    async def cancel_tasks(self) -> None:
        """Cancel every task of the twin (a reset, or shutting down)."""
        for task in list(self._tasks):
            task.cancel()
        for task in list(self._tasks):
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task


def _um(steps: int) -> int:
    return int(steps * 25 // 2)  # 12.5 µm/step, rounded down (PROTOCOL.md 7.1)


def _strs(fields: dict[str, object]) -> dict[str, str]:
    return {k: str(v) for k, v in fields.items()}
