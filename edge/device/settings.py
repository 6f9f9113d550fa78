"""Settings of the device client, validated (unknown keys are refused)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class ClientSettings(BaseModel):
    """Timing and limits of ``DeviceClient`` (PROTOCOL.md sections 4 and 5).

    Attributes
    ----------
    timeout_s
        Time without a final reply or a keepalive for the outstanding request
        after which its line is retransmitted (edge default 0.5 s).
    retries
        Retransmissions of one line before ``DeviceUnresponsive``.
    realtime_limit
        Real-time bytes that may be unanswered at once (3 keeps the device's
        63-byte receive buffer safe).
    realtime_timeout_s
        After this, an unanswered real-time byte is counted as lost and frees
        its slot (a ``!`` during HOLD, for example, is never answered).
    heartbeat_s
        Send ``?`` when nothing was sent for this long; None disables it.
        Keep it well under the device's ``HB T=``.
    connect_settle_s
        Wait after opening the port before the first byte (section 6).
    event_queue
        Messages buffered per ``events()`` subscriber; beyond it the oldest
        are dropped and counted.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    timeout_s: float = Field(default=0.5, gt=0, le=60)
    retries: int = Field(default=3, ge=0, le=20)
    realtime_limit: int = Field(default=3, ge=1, le=3)
    realtime_timeout_s: float = Field(default=0.5, gt=0, le=60)
    heartbeat_s: float | None = Field(default=0.5, gt=0, le=60)
    connect_settle_s: float = Field(default=0.1, ge=0, le=10)
    event_queue: int = Field(default=1000, ge=1, le=1_000_000)
