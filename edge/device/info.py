"""What a device says about itself in its ``HELLO`` reply (PROTOCOL.md 6)."""

from __future__ import annotations

from dataclasses import dataclass

from edge.device.errors import ProtocolMismatch
from protocol.codec import PROTOCOL_VERSION
from protocol.messages import Reply

#: Protocol versions this host speaks.
KNOWN_PROTOCOLS: frozenset[int] = frozenset({PROTOCOL_VERSION})

RESET_CAUSES = frozenset({"POR", "EXT", "BOR", "WDT", "JTAG", "UNK"})


@dataclass(frozen=True)
class DeviceInfo:
    """Typed ``HELLO`` reply.

    Attributes
    ----------
    fw
        Firmware version (semver text).
    proto
        Protocol version.
    build
        Build id.
    boot
        Boot counter, kept in the board's EEPROM; a change means a reboot.
    reset
        Cause of the last reset: POR, EXT, BOR, WDT, JTAG or UNK.
    board
        Board name; ``TWIN`` for the Python twin (simulated).
    caps
        Capabilities, e.g. ``("XY", "POL", "LED", ...)``.
    cmds
        The verbs of the device's command table, in its order.
    """

    fw: str
    proto: int
    build: str
    boot: int
    reset: str
    board: str
    caps: tuple[str, ...]
    cmds: tuple[str, ...]

    @property
    def simulated(self) -> bool:
        """True when the device says it is an emulation (the Python twin)."""
        return self.board == "TWIN"

    @classmethod
    def from_reply(cls, reply: Reply, *, port: str = "device") -> DeviceInfo:
        """Decode a ``HELLO`` reply; refuse an unknown protocol or a reply missing fields.

        Raises
        ------
        ProtocolMismatch
            If ``proto`` is not a version this host knows, or a field is
            missing or malformed.
        """
        f = reply.fields
        proto_text = f.get("proto")
        if proto_text is None or not proto_text.isdigit():
            raise ProtocolMismatch(port, f"HELLO reply has no valid proto= field: {f}")
        proto = int(proto_text)
        if proto not in KNOWN_PROTOCOLS:
            known = ", ".join(str(p) for p in sorted(KNOWN_PROTOCOLS))
            raise ProtocolMismatch(
                port, f"device speaks protocol {proto}; this host knows only {known}"
            )
        missing = [
            k for k in ("fw", "build", "boot", "reset", "board", "caps", "cmds") if k not in f
        ]
        if missing:
            raise ProtocolMismatch(port, f"HELLO reply lacks {', '.join(missing)}")
        if not f["boot"].isdigit():
            raise ProtocolMismatch(port, f"HELLO boot={f['boot']!r} is not a counter")
        return cls(
            fw=f["fw"],
            proto=proto,
            build=f["build"],
            boot=int(f["boot"]),
            reset=f["reset"] if f["reset"] in RESET_CAUSES else "UNK",
            board=f["board"],
            caps=tuple(c for c in f["caps"].split(",") if c),
            cmds=tuple(c for c in f["cmds"].split(",") if c),
        )
