"""Message models of the fleet topics, and their JSON encoding.

Every payload carries ``"v": 1`` (the schema version) and UTC timestamps in ISO 8601.
The JSON Schemas in ``edge/mqtt/schemas/`` are the published contract; the tests
validate what these models emit against them.
"""

from __future__ import annotations

import json
from datetime import UTC, datetime
from enum import StrEnum
from typing import Annotated, Literal, TypeVar
from uuid import uuid4

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from edge.mqtt.errors import PayloadError
from edge.mqtt.topics import SEGMENT_PATTERN

SCHEMA_VERSION: Literal[1] = 1
Segment = Annotated[str, Field(pattern=SEGMENT_PATTERN)]
CorrelationId = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9._:+-]+$")]
Scalar = str | int | float | bool | None
M = TypeVar("M", bound=BaseModel)


def utc_now() -> datetime:
    """The current time, timezone-aware in UTC."""
    return datetime.now(UTC)


class _Message(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    def to_json(self) -> bytes:
        """UTF-8 JSON payload (``None`` fields kept, so the schema sees every key)."""
        return self.model_dump_json().encode()


class RigState(StrEnum):
    """What the rig is doing. ``offline`` is also implied by availability=offline."""

    IDLE = "idle"
    HOMING = "homing"
    SCANNING = "scanning"
    PAUSED = "paused"
    ALARM = "alarm"
    OFFLINE = "offline"


class LightDose(_Message):
    """Light the painting has received in this scan (conservation record).

    Attributes
    ----------
    lux_hours
        Illuminance dose on the most-exposed area, lx·h.
    led_on_s, projector_on_s
        Cumulative on-time of the gloss LED panel and of the fringe projector, s.
    """

    lux_hours: float = Field(default=0.0, ge=0)
    led_on_s: float = Field(default=0.0, ge=0)
    projector_on_s: float = Field(default=0.0, ge=0)


class FringeExposureInfo(_Message):
    """How the tile being captured exposes its fringes (metered from its colour frames).

    Attributes
    ----------
    tile_id
        The tile, e.g. ``r01_c02``.
    base_s
        Exposure of the base fringe set, s.
    brackets
        Extra fringe sets, as multiples of ``base_s`` (empty: none).
    metered_fraction
        Level of the brightest passage at ``base_s``, fraction of full scale.
    metered_share
        Share of the frame that was metered, in (0, 1]: 1 for the whole frame, less
        when only the painting was (``FringeExposure.metered_share``). Optional in
        the schema: rigs from before it existed do not send it.
    """

    tile_id: str = Field(min_length=1, max_length=64)
    base_s: float = Field(gt=0)
    brackets: tuple[float, ...] = ()
    metered_fraction: float | None = Field(default=None, ge=0)
    metered_share: float | None = Field(default=None, gt=0, le=1)


class ErrorInfo(_Message):
    """The last error the rig reported."""

    code: str = Field(min_length=1, max_length=64)
    message: str = Field(max_length=500)
    at: datetime


class RigStatus(_Message):
    """Retained snapshot on ``.../state``.

    ``tile_index`` is 1-based: the tile being captured (or last captured) out of
    ``tiles_total``. ``eta`` is the estimated finish time of the scan.
    """

    v: Literal[1] = SCHEMA_VERSION
    site: Segment
    rig: Segment
    state: RigState = RigState.IDLE
    painting: str | None = Field(default=None, max_length=200)
    tile_index: int | None = Field(default=None, ge=1)
    tiles_total: int | None = Field(default=None, ge=1)
    eta: datetime | None = None
    last_error: ErrorInfo | None = None
    light_dose: LightDose = LightDose()
    fringe_exposure: FringeExposureInfo | None = None
    firmware_version: str | None = Field(default=None, max_length=64)
    software_version: str = Field(max_length=64)
    updated_at: datetime


class Heartbeat(_Message):
    """Retained on ``.../heartbeat``; ``interval_s`` lets a dashboard judge staleness."""

    v: Literal[1] = SCHEMA_VERSION
    at: datetime
    seq: int = Field(ge=0)
    interval_s: float = Field(gt=0)


class EventKind(StrEnum):
    """Kinds of ``.../event`` messages."""

    SCAN_STARTED = "scan_started"
    TILE_DONE = "tile_done"
    ALARM = "alarm"
    FAULT_RECOVERED = "fault_recovered"
    SCAN_FINISHED = "scan_finished"
    SCAN_ABORTED = "scan_aborted"


class RigEvent(_Message):
    """One event on ``.../event``. ``event_id`` is unique, for de-duplication downstream."""

    v: Literal[1] = SCHEMA_VERSION
    event_id: str = Field(default_factory=lambda: uuid4().hex, pattern=r"^[0-9a-f]{32}$")
    kind: EventKind
    site: Segment
    rig: Segment
    at: datetime
    painting: str | None = Field(default=None, max_length=200)
    tile_index: int | None = Field(default=None, ge=1)
    detail: str = Field(default="", max_length=500)
    data: dict[str, Scalar] = Field(default_factory=dict)


class CommandKind(StrEnum):
    """Remote commands a rig accepts on ``.../cmd``."""

    PAUSE = "pause"
    RESUME = "resume"
    ABORT = "abort"
    STATUS = "status"


class RigCommand(_Message):
    """A command from an operator. The broker's ACL decides who may send one."""

    v: Literal[1] = SCHEMA_VERSION
    correlation_id: CorrelationId
    command: CommandKind
    reason: str | None = Field(default=None, max_length=200)
    issued_by: str | None = Field(default=None, max_length=64)
    issued_at: datetime | None = None


class CommandReply(_Message):
    """Reply on ``.../cmd/reply``.

    ``correlation_id`` and ``command`` are ``None`` only when the request was too
    malformed to carry them. A reply to ``status`` carries the current snapshot.
    """

    v: Literal[1] = SCHEMA_VERSION
    correlation_id: CorrelationId | None
    command: CommandKind | None
    ok: bool
    detail: str = Field(default="", max_length=500)
    site: Segment
    rig: Segment
    at: datetime
    status: RigStatus | None = None


def decode_json_object(payload: bytes | bytearray | str) -> dict[str, object]:
    """Parse a payload that must be a JSON object."""
    try:
        value = json.loads(payload)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PayloadError(f"not JSON: {exc}") from None
    if not isinstance(value, dict):
        raise PayloadError(f"expected a JSON object, got {type(value).__name__}")
    return value


def parse_model(model: type[M], payload: bytes | bytearray | str) -> M:
    """Decode and validate ``payload`` as ``model``; raise :class:`PayloadError` on failure."""
    obj = decode_json_object(payload)
    try:
        return model.model_validate(obj)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "<root>"
        raise PayloadError(f"{where}: {first['msg']}") from None
