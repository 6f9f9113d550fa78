"""Client of the emulators' control channel, and the ``EmulatedRig`` protocol.

Both emulated devices (the Python twin and the real firmware under simavr)
expose a JSON-lines control channel on a UNIX stream socket, specified in
``docs/emulator-control.md``. Tests and benchmarks use it to act on the
*simulated* rig and to read the simulated hardware's truth (step pulses,
carriage position, light on-times). The edge service never uses it.

``ControlClient`` is a small blocking client (one request, one reply, in
order). ``RigControl`` adds the typed requests on top of it; ``EmulatedRig``
is the structural type that ``TwinDevice`` and ``SimavrDevice`` satisfy.
"""

from __future__ import annotations

import json
import socket
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Protocol, runtime_checkable

EmulatorKind = Literal["twin", "simavr"]


class EmulatorError(Exception):
    """Base class of the emulator area's errors."""


class ControlChannelError(EmulatorError):
    """The control channel could not be reached or broke down."""


class ControlRequestError(EmulatorError):
    """The emulator answered a control request with ``"ok": false``."""

    def __init__(self, cmd: str, error: str) -> None:
        super().__init__(f"control request {cmd!r} failed: {error}")
        self.cmd = cmd
        self.error = error


class ControlUnsupportedError(ControlRequestError):
    """The emulator cannot honour this request (``"unsupported: ..."``)."""


@dataclass(frozen=True)
class EmulatorHello:
    """Reply of ``hello``: which emulator this is and where its pty lives."""

    kind: EmulatorKind
    pty: str
    version: str


@dataclass(frozen=True)
class StepCount:
    """Step pulses counted on one step pin, split by the direction pin's level."""

    pos: int
    neg: int

    @property
    def net(self) -> int:
        """Net steps in the positive direction."""
        return self.pos - self.neg


@dataclass(frozen=True)
class StepCounts:
    """Step pulses of the three steppers since the emulator started."""

    x: StepCount
    y: StepCount
    pol: StepCount


@dataclass(frozen=True)
class Carriage:
    """Modelled position of the mechanics: µm from the min switches, degrees from the index."""

    x_um: float
    y_um: float
    pol_deg: float


LightSource = Literal["LED", "PROJ", "SHUT0", "SHUT1", "SHUT2", "TRIG0", "TRIG1", "TRIG2"]


@dataclass(frozen=True)
class LightInterval:
    """One on-interval of one light, in µs since the emulator started; ``off_us`` None while on."""

    src: str
    level: int
    on_us: int
    off_us: int | None

    def duration_us(self, now_us: int) -> int:
        """On-time of this interval, counting an open interval up to ``now_us``."""
        end = now_us if self.off_us is None else self.off_us
        return end - self.on_us


@dataclass(frozen=True)
class LightLog:
    """Every light on-interval since the emulator started, and the emulator's clock."""

    now_us: int
    intervals: tuple[LightInterval, ...]

    def of(self, src: str) -> tuple[LightInterval, ...]:
        """The intervals of one source, in the order they started."""
        return tuple(i for i in self.intervals if i.src == src)

    def on_now(self) -> tuple[LightInterval, ...]:
        """Intervals that are still open."""
        return tuple(i for i in self.intervals if i.off_us is None)


class ControlClient:
    """Blocking JSON-lines client of one emulator's control socket.

    Parameters
    ----------
    path
        The UNIX socket path given to the emulator with ``--control``.
    timeout
        Seconds to wait for the socket to appear on connect, and for each reply.
    """

    def __init__(self, path: str | Path, *, timeout: float = 10.0) -> None:
        self.path = Path(path)
        self.timeout = timeout
        self._sock: socket.socket | None = None
        self._buf = b""
        self._lock = threading.Lock()

    def connect(self) -> None:
        """Connect, waiting up to ``timeout`` for the emulator to create the socket."""
        deadline = time.monotonic() + self.timeout
        last: OSError | None = None
        while time.monotonic() < deadline:
            sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            try:
                sock.connect(str(self.path))
            except OSError as exc:  # not there yet, or not listening yet
                sock.close()
                last = exc
                time.sleep(0.02)
                continue
            sock.settimeout(self.timeout)
            self._sock = sock
            return
        raise ControlChannelError(f"control socket {self.path} not reachable: {last}")

    def close(self) -> None:
        """Close the socket (the emulator keeps running)."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> ControlClient:
        if self._sock is None:
            self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def request(self, cmd: str, **fields: Any) -> dict[str, Any]:
        """Send one request and return its reply; raise ``ControlRequestError`` if not ok."""
        with self._lock:
            if self._sock is None:
                self.connect()
            assert self._sock is not None
            line = json.dumps({"cmd": cmd, **fields}, separators=(",", ":")) + "\n"
            try:
                self._sock.sendall(line.encode())
                raw = self._read_line()
            except (OSError, TimeoutError) as exc:
                raise ControlChannelError(f"control request {cmd!r}: {exc}") from exc
        try:
            reply = json.loads(raw)
        except json.JSONDecodeError as exc:
            raise ControlChannelError(f"control reply to {cmd!r} is not JSON: {raw!r}") from exc
        if not isinstance(reply, dict) or "ok" not in reply:
            raise ControlChannelError(f"control reply to {cmd!r} has no 'ok': {raw!r}")
        if not reply["ok"]:
            error = str(reply.get("error", "no error text"))
            if error.startswith("unsupported"):
                raise ControlUnsupportedError(cmd, error)
            raise ControlRequestError(cmd, error)
        return reply

    def _read_line(self) -> bytes:
        assert self._sock is not None
        while b"\n" not in self._buf:
            chunk = self._sock.recv(65536)
            if not chunk:
                raise ControlChannelError(f"control socket {self.path} closed by the emulator")
            self._buf += chunk
        line, _, self._buf = self._buf.partition(b"\n")
        return line


def _step_count(obj: Any) -> StepCount:
    return StepCount(pos=int(obj["pos"]), neg=int(obj["neg"]))


class RigControl:
    """Typed requests of the control channel over a ``ControlClient``.

    Usable on its own (``RigControl(ControlClient(path))`` for an emulator
    started elsewhere) or as a base class: ``TwinDevice`` and ``SimavrDevice``
    inherit it and set ``self.client`` once their emulator is up.
    """

    client: ControlClient

    def __init__(self, client: ControlClient) -> None:
        self.client = client

    def hello(self) -> EmulatorHello:
        """Identify the emulator."""
        r = self.client.request("hello")
        return EmulatorHello(kind=r["kind"], pty=str(r["pty"]), version=str(r["version"]))

    def time_us(self) -> int:
        """Simulated µs since the device's last boot."""
        return int(self.client.request("time")["now_us"])

    def estop(self, on: bool) -> None:
        """Press (``True``) or release (``False``) the simulated e-stop."""
        self.client.request("estop", on=on)

    def reset(self) -> None:
        """Hard-reset the simulated board; the carriage stays where it is."""
        self.client.request("reset")

    def steps(self) -> StepCounts:
        """Step pulses counted on the step pins since the emulator started."""
        r = self.client.request("steps")
        return StepCounts(x=_step_count(r["x"]), y=_step_count(r["y"]), pol=_step_count(r["pol"]))

    def carriage(self) -> Carriage:
        """Modelled mechanical position."""
        r = self.client.request("carriage")
        return Carriage(x_um=float(r["x_um"]), y_um=float(r["y_um"]), pol_deg=float(r["pol_deg"]))

    def lights(self) -> LightLog:
        """Every light on-interval since the emulator started."""
        r = self.client.request("lights")
        intervals = tuple(
            LightInterval(
                src=str(i["src"]),
                level=int(i["level"]),
                on_us=int(i["on_us"]),
                off_us=None if i["off_us"] is None else int(i["off_us"]),
            )
            for i in r["intervals"]
        )
        return LightLog(now_us=int(r["now_us"]), intervals=intervals)

    def distance(self, d1_um: int, d2_um: int) -> None:
        """Set what the two simulated distance meters see."""
        self.client.request("distance", d1_um=d1_um, d2_um=d2_um)

    def limit(self, axis: Literal["X", "Y"], closed: bool | None) -> None:
        """Force a limit switch closed/open; ``None`` returns it to the mechanical model."""
        self.client.request("limit", axis=axis, closed=closed)

    def fault(
        self,
        *,
        drop: float | None = None,
        garble: float | None = None,
        delay_ms: float | None = None,
        hang: bool | None = None,
        seed: int | None = None,
    ) -> None:
        """Switch byte-level faults (twin only); omitted keys keep their value."""
        fields: dict[str, Any] = {
            k: v
            for k, v in {
                "drop": drop,
                "garble": garble,
                "delay_ms": delay_ms,
                "hang": hang,
                "seed": seed,
            }.items()
            if v is not None
        }
        self.client.request("fault", **fields)

    def quit(self) -> None:
        """Stop the emulator."""
        self.client.request("quit")


@runtime_checkable
class EmulatedRig(Protocol):
    """What tests and benchmarks need from an emulated device (twin or simavr).

    ``port`` is the pty path a serial client opens; ``kind`` names the
    emulator; the methods are the typed control-channel requests of
    ``RigControl``. ``TwinDevice`` and ``SimavrDevice`` satisfy it.
    """

    @property
    def port(self) -> str:
        """Path of the serial pty."""
        ...

    @property
    def kind(self) -> EmulatorKind:
        """``"twin"`` or ``"simavr"``."""
        ...

    def hello(self) -> EmulatorHello:
        """Identify the emulator."""
        ...

    def time_us(self) -> int:
        """Simulated µs since the device's last boot."""
        ...

    def estop(self, on: bool) -> None:
        """Press or release the simulated e-stop."""
        ...

    def reset(self) -> None:
        """Hard-reset the simulated board."""
        ...

    def steps(self) -> StepCounts:
        """Step pulses counted on the step pins."""
        ...

    def carriage(self) -> Carriage:
        """Modelled mechanical position."""
        ...

    def lights(self) -> LightLog:
        """Every light on-interval since the emulator started."""
        ...

    def distance(self, d1_um: int, d2_um: int) -> None:
        """Set what the distance meters see."""
        ...

    def limit(self, axis: Literal["X", "Y"], closed: bool | None) -> None:
        """Force a limit switch."""
        ...

    def fault(
        self,
        *,
        drop: float | None = None,
        garble: float | None = None,
        delay_ms: float | None = None,
        hang: bool | None = None,
        seed: int | None = None,
    ) -> None:
        """Switch byte-level faults (twin only)."""
        ...
