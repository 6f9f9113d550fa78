"""Error (E) and alarm (A) codes of the protocol and their texts.

The numbers are normative (PROTOCOL.md section 10); the texts live in
``codes.toml`` next to this module so that they can be translated or improved
without touching code.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from enum import IntEnum
from functools import cache
from pathlib import Path
from typing import Literal


class ErrorCode(IntEnum):
    """E-codes carried by ``err`` replies."""

    CRC_MISMATCH = 1
    LINE_TOO_LONG = 2
    UNKNOWN_COMMAND = 3
    MALFORMED_LINE = 4
    MISSING_ARGUMENT = 5
    BAD_VALUE = 6
    UNKNOWN_ARGUMENT = 7
    BUSY = 8
    ALARM_ACTIVE = 9
    NOT_HOMED = 10
    OUTSIDE_SOFT_LIMITS = 11
    ABORTED = 12
    HOMING_FAILED = 13
    SEQUENCE_ERROR = 14
    RECEIVE_OVERRUN = 15
    ESTOP_ACTIVE = 16
    LIMIT_HIT = 17


class AlarmCode(IntEnum):
    """A-codes carried by ``al`` lines and the ``alarm=`` status field."""

    ESTOP = 1
    HEARTBEAT_LOST = 2
    HARD_LIMIT = 3


#: Errors that mean the line was not understood, so nothing ran and the host
#: retransmits its outstanding line at once (PROTOCOL.md section 5).
RETRANSMIT_AT_ONCE: frozenset[int] = frozenset(
    {
        ErrorCode.CRC_MISMATCH,
        ErrorCode.LINE_TOO_LONG,
        ErrorCode.MALFORMED_LINE,
        ErrorCode.RECEIVE_OVERRUN,
    }
)


@dataclass(frozen=True)
class CodeInfo:
    """What the host knows about one code."""

    kind: Literal["error", "alarm"]
    number: int
    name: str
    text: str
    hint: str

    @property
    def label(self) -> str:
        """The code as written on the wire, e.g. ``E3`` or ``A1``."""
        return f"{'E' if self.kind == 'error' else 'A'}{self.number}"


class CodesFileError(ValueError):
    """``codes.toml`` is missing a field or has an unexpected one."""


_FIELDS = {"name", "text", "hint"}


def _parse_section(kind: Literal["error", "alarm"], table: object) -> dict[int, CodeInfo]:
    if not isinstance(table, dict):
        raise CodesFileError(f"codes.toml: [{kind}] must be a table")
    out: dict[int, CodeInfo] = {}
    for key, entry in table.items():
        where = f"codes.toml: [{kind}.{key}]"
        if not key.isdigit() or int(key) < 1:
            raise CodesFileError(f"{where}: code must be a positive integer")
        if not isinstance(entry, dict) or set(entry) != _FIELDS:
            raise CodesFileError(f"{where}: needs exactly the keys {sorted(_FIELDS)}")
        if not all(isinstance(entry[f], str) and entry[f] for f in _FIELDS):
            raise CodesFileError(f"{where}: name, text and hint must be non-empty strings")
        out[int(key)] = CodeInfo(kind, int(key), entry["name"], entry["text"], entry["hint"])
    return out


def parse_codes_toml(text: str) -> tuple[dict[int, CodeInfo], dict[int, CodeInfo]]:
    """Parse the text of a codes file into (errors, alarms) keyed by number."""
    data = tomllib.loads(text)
    unknown = set(data) - {"error", "alarm"}
    if unknown:
        raise CodesFileError(f"codes.toml: unknown section {sorted(unknown)[0]!r}")
    return _parse_section("error", data.get("error", {})), _parse_section(
        "alarm", data.get("alarm", {})
    )


@cache
def _tables() -> tuple[dict[int, CodeInfo], dict[int, CodeInfo]]:
    # Next to this file, not importlib.resources: a tests/protocol folder on
    # sys.path would otherwise shadow the package as a namespace package.
    text = (Path(__file__).parent / "codes.toml").read_text(encoding="utf-8")
    return parse_codes_toml(text)


def error_info(code: int) -> CodeInfo:
    """Return the entry of E-code ``code``; an unknown code gets a generic entry."""
    found = _tables()[0].get(code)
    if found is None:
        return CodeInfo("error", code, "UNKNOWN", f"unknown error E{code}", _UNKNOWN_HINT)
    return found


def alarm_info(code: int) -> CodeInfo:
    """Return the entry of A-code ``code``; an unknown code gets a generic entry."""
    found = _tables()[1].get(code)
    if found is None:
        return CodeInfo("alarm", code, "UNKNOWN", f"unknown alarm A{code}", _UNKNOWN_HINT)
    return found


_UNKNOWN_HINT = "The device sent a code this host does not know; check the protocol version."


def error_text(code: int) -> str:
    """One-line text of E-code ``code`` (e.g. ``error_text(3) == "unknown command"``)."""
    return error_info(code).text


def alarm_text(code: int) -> str:
    """One-line text of A-code ``code`` (e.g. ``alarm_text(1) == "e-stop pressed"``)."""
    return alarm_info(code).text


def all_errors() -> tuple[CodeInfo, ...]:
    """Every E-code in ``codes.toml``, by number."""
    return tuple(v for _, v in sorted(_tables()[0].items()))


def all_alarms() -> tuple[CodeInfo, ...]:
    """Every A-code in ``codes.toml``, by number."""
    return tuple(v for _, v in sorted(_tables()[1].items()))
