"""Read and write the conformance vector files of ``protocol/vectors/``.

Format (``protocol/vectors/README.md``): one record per line, fields
separated by one TAB, ``#`` comments and blank lines ignored, and fields
written as escaped strings: ``\\\\`` backslash, ``\\t`` TAB, ``\\n`` LF, ``\\r``
CR, ``\\xHH`` any byte, ``\\*N{text}`` for ``text`` repeated N times.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

_REPEAT_RE = re.compile(r"\\\*([0-9]+)\{([^}]*)\}")
_SIMPLE = {"\\": b"\\", "t": b"\t", "n": b"\n", "r": b"\r"}


class VectorFormatError(ValueError):
    """A vector file breaks its format; the message names file and line."""


def unescape(text: str) -> bytes:
    """Turn an escaped field into the bytes it stands for.

    Raises
    ------
    ValueError
        On a dangling backslash, an unknown escape or a bad ``\\x``/``\\*``.
    """
    out = bytearray()
    i = 0
    while i < len(text):
        ch = text[i]
        if ch != "\\":
            out += ch.encode("latin-1")
            i += 1
            continue
        if i + 1 >= len(text):
            raise ValueError(f"dangling backslash in {text!r}")
        nxt = text[i + 1]
        if nxt in _SIMPLE:
            out += _SIMPLE[nxt]
            i += 2
        elif nxt == "x":
            digits = text[i + 2 : i + 4]
            if not re.fullmatch(r"[0-9A-Fa-f]{2}", digits):
                raise ValueError(f"bad \\x escape in {text!r}")
            out.append(int(digits, 16))
            i += 4
        elif nxt == "*":
            match = _REPEAT_RE.match(text, i)
            if match is None:
                raise ValueError(f"bad \\* escape in {text!r}")
            out += match.group(2).encode("latin-1") * int(match.group(1))
            i = match.end()
        else:
            raise ValueError(f"unknown escape \\{nxt} in {text!r}")
    return bytes(out)


def escape(data: bytes, *, min_run: int = 12) -> str:
    """Write ``data`` as an escaped field.

    Runs of ``min_run`` or more equal printable bytes are written ``\\*N{c}``.
    """
    out: list[str] = []
    i = 0
    while i < len(data):
        j = i
        while j < len(data) and data[j] == data[i]:
            j += 1
        b = data[i]
        printable = 0x20 <= b <= 0x7E and b not in b"\\{}"
        if j - i >= min_run and printable:
            out.append(f"\\*{j - i}{{{chr(b)}}}")
            i = j
            continue
        if b == 0x5C:
            out.append("\\\\")
        elif b == 0x09:
            out.append("\\t")
        elif b == 0x0A:
            out.append("\\n")
        elif b == 0x0D:
            out.append("\\r")
        elif 0x20 <= b <= 0x7E:
            out.append(chr(b))
        else:
            out.append(f"\\x{b:02X}")
        i += 1
    return "".join(out)


@dataclass(frozen=True)
class VectorRecord:
    """One record of a vector file: its fields (still escaped) and where it is."""

    path: str
    line_number: int
    fields: tuple[str, ...]

    @property
    def where(self) -> str:
        """``file:line`` for messages."""
        return f"{self.path}:{self.line_number}"


def read_records(path: Path, columns: int) -> Iterator[VectorRecord]:
    """Yield the records of a vector file, each with exactly ``columns`` fields.

    Raises
    ------
    VectorFormatError
        If a record has the wrong number of fields.
    """
    text = path.read_text(encoding="ascii")
    for number, line in enumerate(text.split("\n"), start=1):
        if not line or line.startswith("#"):
            continue
        fields = tuple(line.split("\t"))
        if len(fields) != columns:
            raise VectorFormatError(
                f"{path.name}:{number}: {len(fields)} fields, expected {columns}"
            )
        yield VectorRecord(path.name, number, fields)


def vectors_dir() -> Path:
    """The installed ``protocol/vectors`` directory."""
    return Path(__file__).parent / "vectors"
