"""The fleet's topic tree.

::

    paintscan/<site>/<rig>/availability   "online" | "offline", retained; the will
    paintscan/<site>/<rig>/state          RigStatus JSON, retained snapshot
    paintscan/<site>/<rig>/heartbeat      Heartbeat JSON, retained (so age is visible)
    paintscan/<site>/<rig>/event          RigEvent JSON, not retained
    paintscan/<site>/<rig>/cmd            RigCommand JSON, from operators only (ACL)
    paintscan/<site>/<rig>/cmd/reply      CommandReply JSON, not retained
    <discovery_prefix>/<component>/<rig>/<object>/config   Home Assistant discovery
    <discovery_prefix>/status             Home Assistant birth/last will ("online")
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from enum import StrEnum

from edge.mqtt.errors import TopicError

ROOT = "paintscan"
# One topic level: no wildcards, no separators, usable as a Home Assistant node id.
SEGMENT_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$"
_SEGMENT = re.compile(SEGMENT_PATTERN)

AVAILABLE = "online"
NOT_AVAILABLE = "offline"


class Leaf(StrEnum):
    """The last part of a rig topic, after ``paintscan/<site>/<rig>/``."""

    AVAILABILITY = "availability"
    STATE = "state"
    HEARTBEAT = "heartbeat"
    EVENT = "event"
    CMD = "cmd"
    CMD_REPLY = "cmd/reply"


def check_segment(value: str, *, what: str) -> str:
    """Return ``value`` if it is a valid topic segment, else raise :class:`TopicError`."""
    if not _SEGMENT.match(value):
        raise TopicError(
            f"{what} {value!r} is not a valid topic segment "
            "(letters, digits, '_' and '-', at most 64, starting with a letter or digit)"
        )
    return value


@dataclass(frozen=True)
class RigTopics:
    """All topics of one rig."""

    site: str
    rig: str

    def __post_init__(self) -> None:
        check_segment(self.site, what="site")
        check_segment(self.rig, what="rig")

    @property
    def base(self) -> str:
        """``paintscan/<site>/<rig>``."""
        return f"{ROOT}/{self.site}/{self.rig}"

    def topic(self, leaf: Leaf) -> str:
        """Full topic of ``leaf``."""
        return f"{self.base}/{leaf.value}"

    @property
    def availability(self) -> str:
        """Retained ``online``/``offline``; also the MQTT will topic."""
        return self.topic(Leaf.AVAILABILITY)

    @property
    def state(self) -> str:
        """Retained status snapshot."""
        return self.topic(Leaf.STATE)

    @property
    def heartbeat(self) -> str:
        """Retained heartbeat timestamp."""
        return self.topic(Leaf.HEARTBEAT)

    @property
    def event(self) -> str:
        """Event stream."""
        return self.topic(Leaf.EVENT)

    @property
    def cmd(self) -> str:
        """Commands to this rig."""
        return self.topic(Leaf.CMD)

    @property
    def cmd_reply(self) -> str:
        """Replies to commands."""
        return self.topic(Leaf.CMD_REPLY)


FLEET_WILDCARD = f"{ROOT}/#"


def parse_rig_topic(topic: str) -> tuple[RigTopics, Leaf]:
    """Split a ``paintscan/<site>/<rig>/<leaf>`` topic.

    Raises
    ------
    TopicError
        If ``topic`` is not a rig topic of this tree.
    """
    parts = topic.split("/")
    if len(parts) < 4 or parts[0] != ROOT:
        raise TopicError(f"topic {topic!r} is not under {ROOT}/<site>/<rig>/")
    try:
        leaf = Leaf("/".join(parts[3:]))
    except ValueError:
        raise TopicError(f"topic {topic!r}: unknown leaf {'/'.join(parts[3:])!r}") from None
    return RigTopics(parts[1], parts[2]), leaf


def discovery_topic(prefix: str, component: str, rig: str, object_id: str) -> str:
    """Home Assistant discovery topic ``<prefix>/<component>/<rig>/<object_id>/config``."""
    return f"{prefix}/{component}/{rig}/{object_id}/config"


def ha_status_topic(prefix: str) -> str:
    """Topic where Home Assistant announces ``online`` after it (re)starts."""
    return f"{prefix}/status"
