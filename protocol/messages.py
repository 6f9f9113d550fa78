"""Typed protocol messages: the host's requests and the device's lines.

All are frozen dataclasses; the codec (``protocol.codec``) turns them into
bytes and back. Field values are kept as the strings sent on the wire;
``int_field`` and friends convert them where a caller needs numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from protocol.commands import parse_int, split_arg


@dataclass(frozen=True)
class Request:
    """One host line after parsing.

    ``args`` are the normalised (upper-case) tokens in the order given, e.g.
    ``("X=150000", "Y=80000")`` or, for a sequence step, ``("SHUT", "C=4", "D=1000")``.
    ``id`` is 0 for a line without ``N<id>``.
    """

    id: int
    verb: str
    args: tuple[str, ...] = ()

    def arg(self, key: str) -> str | None:
        """Value of ``KEY=VALUE`` argument ``key`` (case-insensitive), or None if absent."""
        wanted = key.upper()
        for token in self.args:
            k, value = split_arg(token)
            if k == wanted and value is not None:
                return value
        return None

    @property
    def op(self) -> str | None:
        """The first bare word of the arguments (the ``SEQ`` operation), or None."""
        for token in self.args:
            if split_arg(token)[1] is None:
                return token
        return None


def _int_field(fields: dict[str, str], key: str) -> int | None:
    value = fields.get(key)
    return None if value is None else parse_int(value)


@dataclass(frozen=True)
class Reply:
    """A final reply: ``ok N<id> k=v...`` or ``err N<id> E<code> k=v...`` (code 0 for ok)."""

    kind: Literal["ok", "err"]
    id: int
    code: int = 0
    fields: dict[str, str] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True for an ``ok`` reply."""
        return self.kind == "ok"

    def int_field(self, key: str) -> int | None:
        """Field ``key`` as an integer, or None if absent or not an integer."""
        return _int_field(self.fields, key)


@dataclass(frozen=True)
class Keepalive:
    """``ka N<id> t=<µs> k=v...``: a long request is still running."""

    id: int
    t_us: int
    fields: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Event:
    """``ev <seq> t=<µs> <NAME> k=v...``: an asynchronous event."""

    seq: int
    t_us: int
    name: str
    fields: dict[str, str] = field(default_factory=dict)

    def int_field(self, key: str) -> int | None:
        """Field ``key`` as an integer, or None if absent or not an integer."""
        return _int_field(self.fields, key)


@dataclass(frozen=True)
class Alarm:
    """``al <seq> t=<µs> A<code> k=v...``: an event that put the device in ALARM."""

    seq: int
    t_us: int
    code: int
    fields: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Status:
    """``st t=<µs> k=v...``: the answer to the real-time ``?``. ``fields`` excludes ``t``."""

    t_us: int
    fields: dict[str, str] = field(default_factory=dict)

    def int_field(self, key: str) -> int | None:
        """Field ``key`` as an integer, or None if absent or not an integer."""
        return _int_field(self.fields, key)


DeviceMessage = Reply | Keepalive | Event | Alarm | Status
