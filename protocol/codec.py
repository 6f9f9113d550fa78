"""Encode and parse protocol lines (PROTOCOL.md sections 2 and 3). No I/O.

Host side: ``encode_request`` builds a line, ``DeviceStreamSplitter`` cuts the
device's byte stream into lines and ``parse_device_line`` decodes each.
Device side (firmware twin, tests): ``HostStreamSplitter`` pulls real-time
bytes out of the input and cuts lines, ``parse_host_line`` gives the exact
verdict of the firmware, ``encode_device_message`` writes replies and events.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from protocol.codes import ErrorCode
from protocol.commands import check_request
from protocol.crc import crc16_ccitt_false
from protocol.messages import Alarm, DeviceMessage, Event, Keepalive, Reply, Request, Status

PROTOCOL_VERSION = 1
BAUD = 250000
MAX_HOST_LINE = 60  # bytes including the LF
MAX_DEVICE_LINE = 240  # bytes including the LF
MAX_ID = 65535
MAX_SEQ = 65535

REALTIME_STATUS = b"?"
REALTIME_HOLD = b"!"
REALTIME_RESUME = b"~"
REALTIME_STOP = b"\x18"
REALTIME_BYTES = frozenset(REALTIME_STATUS + REALTIME_HOLD + REALTIME_RESUME + REALTIME_STOP)

LF = 0x0A
CR = 0x0D

_HOST_BODY_RE = re.compile(r"[A-Za-z0-9_,.=\- ]*")
_HEX4_RE = re.compile(r"[0-9A-Fa-f]{4}")
_ID_RE = re.compile(r"N([1-9][0-9]{0,4})")
_WORD_RE = re.compile(r"[A-Z0-9_]+")
_ARG_RE = re.compile(r"[A-Z0-9_]+(?:=[A-Z0-9_,.\-]*)?")


class ProtocolError(Exception):
    """Base of the codec's errors."""


class LineError(ProtocolError):
    """A host line the device rejects: ``code`` is the E-number it answers with.

    ``id`` is the id the ``err`` reply carries: the line's id when it could be
    trusted, else 0 (CRC mismatch, over-long or malformed line).
    """

    def __init__(self, code: int, id: int = 0, reason: str = "") -> None:
        self.code = int(code)
        self.id = id
        self.reason = reason
        super().__init__(f"E{self.code} (id {id}){': ' + reason if reason else ''}")


class DeviceLineError(ProtocolError):
    """A device line that breaks PROTOCOL.md 2.2 (bad CRC, syntax, length)."""

    def __init__(self, reason: str, line: bytes = b"") -> None:
        self.reason = reason
        self.line = line
        super().__init__(f"{reason}: {line[:80]!r}")


def next_request_id(current: int) -> int:
    """The id after ``current``: incrementing, 65535 wraps to 1 (0 is never used)."""
    return 1 if current >= MAX_ID else current + 1


# ---------------------------------------------------------------- host lines


def encode_request(id: int, verb: str, *args: str, crc: bool = True) -> bytes:
    """Build a host line, with its LF.

    ``id`` 0 leaves the ``N<id>`` prefix out (a person's line). Tokens are
    upper-cased. Only framing is checked here (id range, characters, length);
    the command table is the device's to judge, so tests can send bad commands.

    Raises
    ------
    ValueError
        If ``id`` is outside 0..65535 (or not 0 without a CRC), a token is
        empty or holds a character
        outside ``A-Z 0-9 _ , . = -``, or the line would exceed 60 bytes.
    """
    if not 0 <= id <= MAX_ID:
        raise ValueError(f"request id {id} outside 0..{MAX_ID}")
    if id and not crc:
        raise ValueError("a line with an id needs a CRC (PROTOCOL.md 2.3)")
    tokens = [verb.upper(), *(a.upper() for a in args)]
    for token in tokens:
        if not token or " " in token or not _HOST_BODY_RE.fullmatch(token):
            raise ValueError(f"bad token {token!r} in request")
    body = ((f"N{id} " if id else "") + " ".join(tokens)).encode("ascii")
    line = body + (b"*%04X" % crc16_ccitt_false(body) if crc else b"") + b"\n"
    if len(line) > MAX_HOST_LINE:
        raise ValueError(f"request line is {len(line)} bytes, over {MAX_HOST_LINE}: {line!r}")
    return line


def encode_host_line(request: Request, *, crc: bool = True) -> bytes:
    """Encode a parsed ``Request`` back into a host line (with LF)."""
    return encode_request(request.id, request.verb, *request.args, crc=crc)


def parse_host_line(line: bytes) -> Request:
    """Parse one host line (without its LF) exactly as the firmware does.

    Checks, in order (PROTOCOL.md 2.3): length after dropping CRs (E2),
    characters (E4), CRC suffix form (E4) and value (E1), grammar of id (a
    line with an id needs a CRC), verb and arguments (E4), then the command
    table (E3, E7, E6, E5).

    Raises
    ------
    LineError
        With the E-code and the id the reply carries.
    """
    raw = line.replace(b"\r", b"")
    if len(raw) > MAX_HOST_LINE - 1:
        raise LineError(ErrorCode.LINE_TOO_LONG, 0, f"{len(raw)} bytes before LF")
    if any(b < 0x20 or b > 0x7E or b in REALTIME_BYTES for b in raw):
        raise LineError(ErrorCode.MALFORMED_LINE, 0, "non-printable or real-time byte")
    text = raw.decode("ascii")
    body, star, crc_text = text.partition("*")
    if star:
        if not _HEX4_RE.fullmatch(crc_text):
            raise LineError(ErrorCode.MALFORMED_LINE, 0, "CRC is not four hex digits")
        if crc16_ccitt_false(body.encode("ascii")) != int(crc_text, 16):
            raise LineError(ErrorCode.CRC_MISMATCH, 0, "CRC mismatch")
    if not _HOST_BODY_RE.fullmatch(body):
        raise LineError(ErrorCode.MALFORMED_LINE, 0, "character outside A-Z 0-9 _ , . = -")
    tokens = body.upper().split()
    request_id = 0
    if tokens and tokens[0].startswith("N"):
        match = _ID_RE.fullmatch(tokens[0])
        if match is None or int(match.group(1)) > MAX_ID:
            raise LineError(ErrorCode.MALFORMED_LINE, 0, f"bad request id {tokens[0]!r}")
        if not star:
            raise LineError(ErrorCode.MALFORMED_LINE, 0, "a line with an id needs a CRC")
        request_id = int(match.group(1))
        tokens = tokens[1:]
    if not tokens:
        raise LineError(ErrorCode.MALFORMED_LINE, 0, "no verb")
    verb, args = tokens[0], tuple(tokens[1:])
    if not _WORD_RE.fullmatch(verb):
        raise LineError(ErrorCode.MALFORMED_LINE, 0, f"bad verb {verb!r}")
    for token in args:
        if not _ARG_RE.fullmatch(token):
            raise LineError(ErrorCode.MALFORMED_LINE, 0, f"bad argument {token!r}")
    code = check_request(verb, args)
    if code:
        raise LineError(code, request_id, f"{verb} {' '.join(args)}".strip())
    return Request(request_id, verb, args)


@dataclass(frozen=True)
class RealtimeByte:
    """A real-time byte (``?``, ``!``, ``~`` or 0x18) pulled out of the input."""

    byte: bytes


@dataclass(frozen=True)
class HostLine:
    """A complete host line, without LF and CRs, for ``parse_host_line``."""

    line: bytes


@dataclass(frozen=True)
class OverlongLine:
    """A line of more than 59 bytes before its LF; the device answers ``err N0 E2``."""


HostInput = RealtimeByte | HostLine | OverlongLine


class HostStreamSplitter:
    """The device's incremental input splitter (PROTOCOL.md sections 2 and 3).

    Real-time bytes are pulled out wherever they appear; Ctrl-X also discards
    the half-received line. CRs are dropped. Empty lines are ignored. A line
    with more than 59 bytes before its LF is discarded and reported as one
    ``OverlongLine`` when its LF arrives; only 59 bytes are ever buffered.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._overlong = False

    @property
    def pending(self) -> int:
        """Bytes of the half-received line held (never more than 59)."""
        return len(self._buf)

    def feed(self, data: bytes) -> list[HostInput]:
        """Consume ``data`` and return what completed, in arrival order."""
        out: list[HostInput] = []
        limit = MAX_HOST_LINE - 1
        for b in data:
            if b in REALTIME_BYTES:
                out.append(RealtimeByte(bytes((b,))))
                if b == REALTIME_STOP[0]:
                    self._buf.clear()
                    self._overlong = False
            elif b == CR:
                continue
            elif b == LF:
                if self._overlong:
                    out.append(OverlongLine())
                elif self._buf:
                    out.append(HostLine(bytes(self._buf)))
                self._buf.clear()
                self._overlong = False
            elif len(self._buf) < limit and not self._overlong:
                self._buf.append(b)
            else:
                self._overlong = True
                self._buf.clear()
        return out


# -------------------------------------------------------------- device lines

_KIND_TOKENS = ("ok", "err", "ka", "ev", "al", "st")
_FIELD_KEY_RE = re.compile(r"[a-z0-9_]+")
_FIELD_VALUE_RE = re.compile(r"[\x21-\x7E]+")
_DEV_ID_RE = re.compile(r"N(0|[1-9][0-9]{0,4})")
_SEQ_RE = re.compile(r"([1-9][0-9]{0,4})")
_ECODE_RE = re.compile(r"E([1-9][0-9]{0,4})")
_ACODE_RE = re.compile(r"A([1-9][0-9]{0,4})")
_T_RE = re.compile(r"t=(0|[1-9][0-9]{0,19})")
_NAME_RE = re.compile(r"[A-Z][A-Z0-9_]*")
_FORBIDDEN_IN_VALUE = frozenset(b"*=") | REALTIME_BYTES
_U64_MAX = 2**64 - 1


def _check_field(key: str, value: str) -> None:
    if not _FIELD_KEY_RE.fullmatch(key):
        raise ValueError(f"bad field key {key!r}")
    if not _FIELD_VALUE_RE.fullmatch(value) or any(ord(c) in _FORBIDDEN_IN_VALUE for c in value):
        raise ValueError(f"bad value {value!r} for field {key!r}")


def _format_fields(fields: dict[str, str]) -> list[str]:
    out = []
    for key, value in fields.items():
        _check_field(key, str(value))
        out.append(f"{key}={value}")
    return out


def encode_device_message(msg: DeviceMessage) -> bytes:
    """Write a device message as a line with its CRC and LF.

    Raises
    ------
    ValueError
        If a number is out of range, a key or value breaks the grammar, or the
        line would exceed 240 bytes.
    """
    if isinstance(msg, Reply):
        if not 0 <= msg.id <= MAX_ID:
            raise ValueError(f"reply id {msg.id} outside 0..{MAX_ID}")
        if msg.kind == "ok":
            if msg.code:
                raise ValueError("an ok reply has code 0")
            head = ["ok", f"N{msg.id}"]
        elif msg.kind == "err":
            if msg.code < 1:
                raise ValueError("an err reply needs an E-code >= 1")
            head = ["err", f"N{msg.id}", f"E{msg.code}"]
        else:
            raise ValueError(f"reply kind {msg.kind!r}")
    elif isinstance(msg, Keepalive):
        if not 0 <= msg.id <= MAX_ID:
            raise ValueError(f"keepalive id {msg.id} outside 0..{MAX_ID}")
        head = ["ka", f"N{msg.id}", f"t={_check_t(msg.t_us)}"]
    elif isinstance(msg, Event):
        if not _NAME_RE.fullmatch(msg.name):
            raise ValueError(f"bad event name {msg.name!r}")
        head = ["ev", str(_check_seq(msg.seq)), f"t={_check_t(msg.t_us)}", msg.name]
    elif isinstance(msg, Alarm):
        if msg.code < 1:
            raise ValueError("an alarm needs an A-code >= 1")
        head = ["al", str(_check_seq(msg.seq)), f"t={_check_t(msg.t_us)}", f"A{msg.code}"]
    elif isinstance(msg, Status):
        head = ["st", f"t={_check_t(msg.t_us)}"]
    else:  # pragma: no cover - the union is closed
        raise TypeError(f"not a device message: {msg!r}")
    body = " ".join(head + _format_fields(msg.fields)).encode("ascii")
    line = body + b"*%04X\n" % crc16_ccitt_false(body)
    if len(line) > MAX_DEVICE_LINE:
        raise ValueError(f"device line is {len(line)} bytes, over {MAX_DEVICE_LINE}")
    return line


def _check_t(t_us: int) -> int:
    if not 0 <= t_us <= _U64_MAX:
        raise ValueError(f"timestamp {t_us} outside unsigned 64-bit")
    return t_us


def _check_seq(seq: int) -> int:
    if not 1 <= seq <= MAX_SEQ:
        raise ValueError(f"event sequence number {seq} outside 1..{MAX_SEQ}")
    return seq


def _parse_fields(tokens: list[str], line: bytes) -> dict[str, str]:
    fields: dict[str, str] = {}
    for token in tokens:
        key, sep, value = token.partition("=")
        if not sep or key in fields:
            raise DeviceLineError(f"bad or repeated field {token!r}", line)
        try:
            _check_field(key, value)
        except ValueError as exc:
            raise DeviceLineError(str(exc), line) from None
        fields[key] = value
    return fields


def _parse_t(token: str, line: bytes) -> int:
    match = _T_RE.fullmatch(token)
    if match is None or int(match.group(1)) > _U64_MAX:
        raise DeviceLineError(f"bad timestamp {token!r}", line)
    return int(match.group(1))


def _parse_prefixed(regex: re.Pattern[str], token: str, what: str, line: bytes) -> int:
    match = regex.fullmatch(token)
    if match is None:
        raise DeviceLineError(f"bad {what} {token!r}", line)
    value = int(match.group(1))
    if value > MAX_ID:
        raise DeviceLineError(f"{what} {value} out of range", line)
    return value


def parse_device_line(line: bytes) -> DeviceMessage:
    """Decode one device line (without LF; CRs are ignored).

    Raises
    ------
    DeviceLineError
        On a missing or wrong CRC, a line over 239 bytes, a non-printable
        byte, an unknown kind or a field that breaks PROTOCOL.md 2.2.
    """
    raw = line.replace(b"\r", b"")
    if len(raw) > MAX_DEVICE_LINE - 1:
        raise DeviceLineError(f"device line of {len(raw)} bytes", line)
    if any(b < 0x20 or b > 0x7E or b in REALTIME_BYTES for b in raw):
        raise DeviceLineError("non-printable or real-time byte", line)
    text = raw.decode("ascii")
    body, star, crc_text = text.partition("*")
    if not star or not _HEX4_RE.fullmatch(crc_text):
        raise DeviceLineError("missing or malformed CRC", line)
    if crc16_ccitt_false(body.encode("ascii")) != int(crc_text, 16):
        raise DeviceLineError("CRC mismatch", line)
    tokens = body.split(" ")
    if "" in tokens:
        raise DeviceLineError("empty token (double or edge space)", line)
    kind, rest = tokens[0], tokens[1:]
    need = {"ok": 1, "err": 2, "ka": 2, "ev": 3, "al": 3, "st": 1}.get(kind)
    if need is None:
        raise DeviceLineError(f"unknown kind {kind!r}", line)
    if len(rest) < need:
        raise DeviceLineError(f"{kind} line too short", line)
    if kind in ("ok", "err", "ka"):
        msg_id = _parse_prefixed(_DEV_ID_RE, rest[0], "id", line)
        if kind == "ok":
            return Reply("ok", msg_id, 0, _parse_fields(rest[1:], line))
        if kind == "err":
            code = _parse_prefixed(_ECODE_RE, rest[1], "E-code", line)
            return Reply("err", msg_id, code, _parse_fields(rest[2:], line))
        return Keepalive(msg_id, _parse_t(rest[1], line), _parse_fields(rest[2:], line))
    if kind == "st":
        return Status(_parse_t(rest[0], line), _parse_fields(rest[1:], line))
    seq = _parse_prefixed(_SEQ_RE, rest[0], "sequence number", line)
    t_us = _parse_t(rest[1], line)
    if kind == "ev":
        if not _NAME_RE.fullmatch(rest[2]):
            raise DeviceLineError(f"bad event name {rest[2]!r}", line)
        return Event(seq, t_us, rest[2], _parse_fields(rest[3:], line))
    code = _parse_prefixed(_ACODE_RE, rest[2], "A-code", line)
    return Alarm(seq, t_us, code, _parse_fields(rest[3:], line))


class DeviceStreamSplitter:
    """The host's incremental splitter of the device's byte stream into lines.

    CRs are dropped; lines come without LF and include empty ones (which
    ``parse_device_line`` rejects). A runaway line is cut to 240 bytes so
    memory stays bounded and the parser rejects it as too long.
    """

    def __init__(self) -> None:
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[bytes]:
        """Consume ``data`` and return the lines it completed."""
        self._buf += data.replace(b"\r", b"")
        *lines, rest = bytes(self._buf).split(b"\n")
        self._buf = bytearray(rest[:MAX_DEVICE_LINE])
        return [ln[:MAX_DEVICE_LINE] for ln in lines]
