"""Exceptions of the device client: one base, one class per way a request can fail."""

from __future__ import annotations

from typing import TYPE_CHECKING

from protocol.codes import alarm_info, error_info

if TYPE_CHECKING:
    from edge.device.info import DeviceInfo
    from protocol.messages import Alarm, Reply


class DeviceError(Exception):
    """Base of every error of the device layer."""


class DeviceUnresponsive(DeviceError):  # noqa: N818 - name fixed by the API
    """No final reply after the retries (PROTOCOL.md 5); the link should be reopened."""

    def __init__(self, port: str, line: bytes, attempts: int) -> None:
        self.port, self.line, self.attempts = port, line, attempts
        text = line.decode("ascii", "replace").strip()
        super().__init__(f"{port}: no reply to {text!r} after {attempts} attempts")


class DeviceDisconnected(DeviceError):  # noqa: N818
    """The serial link closed or failed (cable pulled, emulator gone)."""

    def __init__(self, port: str, reason: str) -> None:
        self.port, self.reason = port, reason
        super().__init__(f"{port}: {reason}")


class DeviceRejected(DeviceError):  # noqa: N818
    """The device answered ``err``: ``code`` is the E-number, ``text`` its codes.toml text."""

    def __init__(self, port: str, request: str, reply: Reply) -> None:
        info = error_info(reply.code)
        self.port, self.request, self.reply = port, request, reply
        self.code, self.name, self.text, self.hint = reply.code, info.name, info.text, info.hint
        detail = " ".join(f"{k}={v}" for k, v in reply.fields.items())
        super().__init__(
            f"{port}: {request!r} failed: E{reply.code} {info.text}"
            + (f" ({detail})" if detail else "")
        )


class DeviceAlarm(DeviceRejected):
    """A request refused or cut short because the device is in ALARM (E9, E16, E17).

    ``alarm`` is the last ``al`` line seen, if any (``alarm.code``: A1 e-stop,
    A2 heartbeat lost, A3 hard limit).
    """

    def __init__(self, port: str, request: str, reply: Reply, alarm: Alarm | None) -> None:
        super().__init__(port, request, reply)
        self.alarm = alarm
        if alarm is not None:
            self.args = (f"{self.args[0]}; alarm A{alarm.code} {alarm_info(alarm.code).text}",)


class ProtocolMismatch(DeviceError):  # noqa: N818
    """The device speaks a protocol version this host does not know, or a broken HELLO."""

    def __init__(self, port: str, reason: str) -> None:
        self.port, self.reason = port, reason
        super().__init__(f"{port}: {reason}")


class DeviceRebooted(DeviceError):  # noqa: N818
    """The board restarted (BOOT event, or a new boot counter in HELLO): position is lost.

    ``boot`` is the new boot counter when known, ``previous`` the one seen
    before; ``info`` the new HELLO reply when the reboot was found by ``hello()``.
    """

    def __init__(
        self,
        port: str,
        *,
        boot: int | None,
        previous: int | None,
        reset: str | None = None,
        info: DeviceInfo | None = None,
    ) -> None:
        self.port, self.boot, self.previous, self.reset, self.info = (
            port,
            boot,
            previous,
            reset,
            info,
        )
        super().__init__(
            f"{port}: the board rebooted (boot {previous} -> {boot}, reset {reset or '?'}); "
            "position is lost, home before moving"
        )
