"""Typed status of the device (PROTOCOL.md section 8), from ``st`` lines or ``STATUS`` replies."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, cast

from edge.device.errors import ProtocolMismatch
from protocol.messages import Reply, Status

DeviceState = Literal[
    "IDLE", "HOMING", "MOVING", "TURNING", "SEQUENCE", "EXPOSING", "HOLD", "ALARM"
]
STATES: frozenset[str] = frozenset(
    {"IDLE", "HOMING", "MOVING", "TURNING", "SEQUENCE", "EXPOSING", "HOLD", "ALARM"}
)
_INT_FIELDS = ("x", "y", "pol", "led", "proj", "cam", "estop", "alarm", "hb")


@dataclass(frozen=True)
class DeviceStatus:
    """The status fields, typed.

    Attributes
    ----------
    state
        Device state.
    x_um, y_um
        Carriage position in µm (steps × 12.5 µm).
    pol_mdeg
        Polarizer angle in millidegrees.
    homed
        Homed axes, a subset of ``"XYP"`` (empty when none).
    led
        LED panel level 0–255.
    proj
        Projector output on.
    cam
        Mask of open shutters (bit 0: camera 0 ...).
    estop
        E-stop input active.
    alarm
        Active A-code, 0 for none.
    hb_ms
        Heartbeat timeout in ms, 0 when disarmed.
    t_us
        Device clock (µs since boot) for ``st`` lines, None for a ``STATUS`` reply.
    """

    state: DeviceState
    x_um: int
    y_um: int
    pol_mdeg: int
    homed: str
    led: int
    proj: bool
    cam: int
    estop: bool
    alarm: int
    hb_ms: int
    t_us: int | None = None

    @classmethod
    def from_fields(
        cls, fields: dict[str, str], *, t_us: int | None = None, port: str = "device"
    ) -> DeviceStatus:
        """Decode the status fields.

        Raises
        ------
        ProtocolMismatch
            If a field is missing or malformed.
        """
        state = fields.get("state", "")
        if state not in STATES:
            raise ProtocolMismatch(port, f"status has unknown state {state!r}")
        values: dict[str, int] = {}
        for key in _INT_FIELDS:
            text = fields.get(key)
            if text is None or not text.lstrip("-").isdigit():
                raise ProtocolMismatch(port, f"status field {key}={text!r} is not an integer")
            values[key] = int(text)
        homed = fields.get("homed", "")
        if homed != "-" and not set(homed) <= set("XYP"):
            raise ProtocolMismatch(port, f"status field homed={homed!r} is not a subset of XYP")
        return cls(
            state=cast(DeviceState, state),
            x_um=values["x"],
            y_um=values["y"],
            pol_mdeg=values["pol"],
            homed="" if homed == "-" else homed,
            led=values["led"],
            proj=values["proj"] == 1,
            cam=values["cam"],
            estop=values["estop"] == 1,
            alarm=values["alarm"],
            hb_ms=values["hb"],
            t_us=t_us,
        )

    @classmethod
    def from_message(cls, msg: Status | Reply, *, port: str = "device") -> DeviceStatus:
        """Decode an ``st`` line or an ``ok`` reply to ``STATUS``."""
        t_us = msg.t_us if isinstance(msg, Status) else None
        return cls.from_fields(msg.fields, t_us=t_us, port=port)

    @property
    def lights_off(self) -> bool:
        """True when no light (LED, projector, shutter) is on."""
        return self.led == 0 and not self.proj and self.cam == 0
