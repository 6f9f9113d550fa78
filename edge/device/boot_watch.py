"""What the client knows of the board's boots, and when it refuses to go on.

The boot counter (kept in the board's EEPROM) comes with every ``HELLO``
reply and every ``BOOT`` event. A changed counter means the position, the
``CFG`` values and the heartbeat are gone: requests then raise
``DeviceRebooted`` until ``hello()`` is called again, and the edge service
re-homes. A device that speaks an unknown protocol is refused for good.
"""

from __future__ import annotations

from edge.device.errors import DeviceRebooted, ProtocolMismatch
from edge.device.info import DeviceInfo
from protocol.messages import Event, Reply


class BootWatch:
    """Boot counter, last ``HELLO`` and the reboot not yet acknowledged, of one link.

    Parameters
    ----------
    port
        Name of the link, for errors.
    expected_boot
        Boot counter seen earlier in this session (before a reconnect), or None.
    """

    def __init__(self, port: str, expected_boot: int | None) -> None:
        self._port = port
        self._expected_boot = expected_boot
        self.info: DeviceInfo | None = None
        self._reboot: DeviceRebooted | None = None
        self._mismatch: ProtocolMismatch | None = None

    @property
    def boot(self) -> int | None:
        """Boot counter from the last ``HELLO`` (else the ``expected_boot`` given)."""
        return self.info.boot if self.info is not None else self._expected_boot

    def refuse_unknown_protocol(self) -> None:
        """Raise ``ProtocolMismatch`` if an earlier ``HELLO`` showed one."""
        if self._mismatch is not None:
            raise self._mismatch

    def refuse_after_reboot(self) -> None:
        """Raise ``ProtocolMismatch``, or ``DeviceRebooted`` until the next ``HELLO``."""
        self.refuse_unknown_protocol()
        if self._reboot is not None:
            raise self._reboot

    def on_hello(self, reply: Reply) -> DeviceInfo:
        """Take a ``HELLO`` reply; acknowledges any reboot seen before.

        Raises
        ------
        ProtocolMismatch
            The device speaks a protocol this host does not know (and is refused from now on).
        DeviceRebooted
            The boot counter differs from the one seen before (``info`` holds the new reply).
        """
        try:
            info = DeviceInfo.from_reply(reply, port=self._port)
        except ProtocolMismatch as exc:
            self._mismatch = exc  # refuse to drive a device we do not understand
            raise
        previous = self.boot
        self.info = info
        self._reboot = None
        if previous is not None and previous != info.boot:
            raise DeviceRebooted(
                self._port, boot=info.boot, previous=previous, reset=info.reset, info=info
            )
        return info

    def on_boot_event(self, event: Event) -> DeviceRebooted | None:
        """Take a ``BOOT`` event; the error that requests raise from now on, if any.

        With no boot counter known yet (e.g. the reset that opening the port
        caused) nothing is lost and there is no error.
        """
        previous = self.boot
        if previous is None:
            return None
        self._reboot = DeviceRebooted(
            self._port,
            boot=event.int_field("boot"),
            previous=previous,
            reset=event.fields.get("reset"),
        )
        return self._reboot
