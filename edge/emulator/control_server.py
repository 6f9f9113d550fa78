"""The twin's side of the control channel (docs/emulator-control.md).

A UNIX stream socket speaking JSON lines. Requests are validated here and
applied to the twin through the small ``TwinControlTarget`` interface, so this
module knows the channel's format and nothing of the firmware model.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any, Protocol


class TwinControlTarget(Protocol):
    """What the control server needs from the running twin."""

    def hello(self) -> dict[str, Any]:
        """``kind``, ``pty``, ``version``."""
        ...

    def time_us(self) -> int:
        """Simulated µs since the last boot."""
        ...

    def emu_us(self) -> int:
        """Simulated µs since the emulator started."""
        ...

    def estop(self, on: bool) -> None:
        """Press or release the e-stop."""
        ...

    async def reset(self) -> None:
        """Hard-reset the board."""
        ...

    def steps(self) -> dict[str, Any]:
        """Step pulse counters."""
        ...

    def carriage(self) -> dict[str, Any]:
        """Modelled mechanical position."""
        ...

    def lights(self) -> dict[str, Any]:
        """The light log."""
        ...

    def distance(self, d1_um: int, d2_um: int) -> None:
        """Set the distance meters."""
        ...

    def limit(self, axis: str, closed: bool | None) -> None:
        """Force a limit switch."""
        ...

    def fault(self, changes: dict[str, Any]) -> None:
        """Change byte-level faults."""
        ...

    def quit(self) -> None:
        """Stop the emulator."""
        ...


class BadControlRequestError(Exception):
    """A control request with a missing or ill-typed field."""


def _field(req: dict[str, Any], key: str, kind: type | tuple[type, ...]) -> Any:
    if key not in req:
        raise BadControlRequestError(f"missing field '{key}'")
    value = req[key]
    if isinstance(value, bool) and kind in (int, float, (int, float)):
        raise BadControlRequestError(f"field '{key}' must be a number")
    if not isinstance(value, kind):
        raise BadControlRequestError(f"field '{key}' has the wrong type")
    return value


_FAULT_KEYS: dict[str, type | tuple[type, ...]] = {
    "drop": (int, float),
    "garble": (int, float),
    "delay_ms": (int, float),
    "hang": bool,
    "seed": int,
}


async def handle_request(target: TwinControlTarget, req: dict[str, Any]) -> dict[str, Any]:
    """Apply one control request and return its reply object."""
    cmd = req.get("cmd")
    if cmd == "hello":
        return target.hello()
    if cmd == "time":
        return {"now_us": target.time_us(), "emu_us": target.emu_us()}
    if cmd == "estop":
        target.estop(_field(req, "on", bool))
        return {}
    if cmd == "reset":
        await target.reset()
        return {}
    if cmd == "steps":
        return target.steps()
    if cmd == "carriage":
        return target.carriage()
    if cmd == "lights":
        return target.lights()
    if cmd == "distance":
        d1, d2 = _field(req, "d1_um", int), _field(req, "d2_um", int)
        for d in (d1, d2):
            if not 0 <= d <= 2_000_000:
                raise BadControlRequestError(f"distance {d} µm outside 0..2000000")
        target.distance(d1, d2)
        return {}
    if cmd == "limit":
        axis = _field(req, "axis", str)
        if axis not in ("X", "Y"):
            raise BadControlRequestError(f"axis must be 'X' or 'Y', not {axis!r}")
        closed = req.get("closed")
        if closed is not None and not isinstance(closed, bool):
            raise BadControlRequestError("field 'closed' must be true, false or null")
        target.limit(axis, closed)
        return {}
    if cmd == "fault":
        changes: dict[str, Any] = {}
        for key, value in req.items():
            if key == "cmd":
                continue
            if key not in _FAULT_KEYS:
                raise BadControlRequestError(f"unknown fault '{key}'")
            changes[key] = _field(req, key, _FAULT_KEYS[key])
            if key in ("drop", "garble") and not 0 <= value <= 1:
                raise BadControlRequestError(f"fault '{key}' must be a probability 0..1")
            if key == "delay_ms" and value < 0:
                raise BadControlRequestError("fault 'delay_ms' must be >= 0")
        target.fault(changes)
        return {}
    if cmd == "quit":
        target.quit()
        return {}
    raise BadControlRequestError(f"unknown cmd '{cmd}'")


async def serve_control(
    path: Path, target: TwinControlTarget
) -> tuple[asyncio.AbstractServer, Callable[[], Awaitable[None]]]:
    """Listen on ``path``; return the server and a coroutine function that closes it."""
    with contextlib.suppress(FileNotFoundError):
        path.unlink()

    async def client(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            while line := await reader.readline():
                try:
                    req = json.loads(line)
                    if not isinstance(req, dict):
                        raise BadControlRequestError("request must be a JSON object")
                    reply = {"ok": True, **await handle_request(target, req)}
                except (json.JSONDecodeError, BadControlRequestError) as exc:
                    reply = {"ok": False, "error": str(exc)}
                writer.write(json.dumps(reply, separators=(",", ":")).encode() + b"\n")
                await writer.drain()
        except (ConnectionError, asyncio.CancelledError):
            pass
        finally:
            writer.close()

    server = await asyncio.start_unix_server(client, path=str(path))

    async def close() -> None:
        server.close()
        with contextlib.suppress(Exception):
            await asyncio.wait_for(server.wait_closed(), 1.0)
        with contextlib.suppress(FileNotFoundError):
            path.unlink()

    return server, close
