"""Checking incoming commands and remembering the replies sent.

The broker has already authenticated the sender and checked the ACL before a message
reaches the rig; this module checks the payload itself. A malformed payload gets an
error reply (with its correlation id when one can be read) and is otherwise ignored.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from datetime import datetime

from pydantic import TypeAdapter, ValidationError

from edge.mqtt.errors import PayloadError
from edge.mqtt.messages import (
    CommandKind,
    CommandReply,
    CorrelationId,
    RigCommand,
    decode_json_object,
    parse_model,
)

_CID = TypeAdapter(CorrelationId)


@dataclass(frozen=True)
class Refusal:
    """A command payload that was refused, with the error reply to send."""

    reply: CommandReply


def _salvage(payload: bytes) -> tuple[str | None, CommandKind | None]:
    """Correlation id and command of a refused payload, where they are readable."""
    try:
        obj = decode_json_object(payload)
    except PayloadError:
        return None, None
    cid: str | None = None
    kind: CommandKind | None = None
    try:
        cid = _CID.validate_python(obj.get("correlation_id"))
    except ValidationError:
        cid = None
    try:
        kind = CommandKind(str(obj.get("command")))
    except ValueError:
        kind = None
    return cid, kind


def check_command(payload: bytes, *, site: str, rig: str, now: datetime) -> RigCommand | Refusal:
    """Validate a ``.../cmd`` payload.

    Returns the command, or a :class:`Refusal` carrying the error reply.
    """
    try:
        return parse_model(RigCommand, payload)
    except PayloadError as exc:
        cid, kind = _salvage(payload)
        detail = f"malformed command: {exc}"[:500]
        reply = CommandReply(
            correlation_id=cid, command=kind, ok=False, detail=detail, site=site, rig=rig, at=now
        )
        return Refusal(reply)


class ReplyLog:
    """Recently seen correlation ids and their replies, to answer re-deliveries.

    MQTT QoS 1 may deliver a command twice; the second delivery must not move the rig
    again, so it is answered from this log (or ignored while the first is pending).
    """

    def __init__(self, capacity: int = 256) -> None:
        self._capacity = capacity
        self._seen: OrderedDict[str, CommandReply | None] = OrderedDict()

    def seen(self, correlation_id: str) -> bool:
        """Whether a command with this id arrived recently."""
        return correlation_id in self._seen

    def reply_for(self, correlation_id: str) -> CommandReply | None:
        """The reply sent for this id, ``None`` while pending or unknown."""
        return self._seen.get(correlation_id)

    def note_request(self, correlation_id: str) -> None:
        """Record that a command with this id was accepted and is pending."""
        self._seen[correlation_id] = None
        self._seen.move_to_end(correlation_id)
        while len(self._seen) > self._capacity:
            self._seen.popitem(last=False)

    def note_reply(self, reply: CommandReply) -> None:
        """Record the reply sent for a command."""
        if reply.correlation_id is not None and reply.correlation_id in self._seen:
            self._seen[reply.correlation_id] = reply
