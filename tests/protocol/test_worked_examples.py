"""Every line of PROTOCOL.md section 11 parses with a correct CRC, and each reply fits its line."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import pytest

from protocol.codec import LineError, parse_device_line, parse_host_line
from protocol.commands import COMMANDS
from protocol.make_examples import HEADING, render_section
from protocol.messages import Alarm, DeviceMessage, Reply

SPEC = Path(__file__).resolve().parents[2] / "protocol" / "PROTOCOL.md"
REALTIME = {"(?)": b"?", "(!)": b"!", "(~)": b"~", "(^X)": b"\x18"}


@dataclass(frozen=True)
class HostEntry:
    text: str
    verdict: str  # OK or E<n>
    id: int
    verb: str


Entry = HostEntry | DeviceMessage | bytes  # bytes: a real-time byte


def _section() -> str:
    text = SPEC.read_text(encoding="utf-8")
    return text[text.index(HEADING) :]


def _blocks() -> list[list[Entry]]:
    blocks = []
    for body in re.findall(r"^```\n(.*?)^```$", _section(), re.M | re.S):
        entries: list[Entry] = []
        for line in body.splitlines():
            if line.startswith("#") or line.strip() == ">":
                continue
            if line.startswith("< "):
                entries.append(parse_device_line(line[2:].encode("ascii")))
            elif line[2:] in REALTIME:
                entries.append(REALTIME[line[2:]])
            else:
                assert line.startswith("> "), line
                try:
                    req = parse_host_line(line[2:].encode("ascii"))
                    entries.append(HostEntry(line, "OK", req.id, req.verb))
                except LineError as exc:
                    entries.append(HostEntry(line, f"E{exc.code}", exc.id, "-"))
        blocks.append(entries)
    return blocks


def test_section_11_is_what_make_examples_renders() -> None:
    assert _section() == render_section()


def test_every_example_line_parses_with_a_correct_crc() -> None:
    blocks = _blocks()  # parse_device_line raises on a wrong CRC
    assert len(blocks) >= 15
    assert sum(len(b) for b in blocks) > 150


def _answers() -> list[tuple[HostEntry, Reply]]:
    pairs = []
    for entries in _blocks():
        for i, entry in enumerate(entries):
            if not isinstance(entry, HostEntry):
                continue
            reply = next(
                (e for e in entries[i + 1 :] if isinstance(e, Reply) and e.id == entry.id), None
            )
            assert reply is not None, f"no reply to {entry.text!r}"
            pairs.append((entry, reply))
    return pairs


def test_each_host_line_is_answered_as_its_verdict_says() -> None:
    for host, reply in _answers():
        if host.verdict == "OK":
            assert reply.kind == "ok" or reply.code >= 8, (host.text, reply)
        else:
            assert (reply.kind, f"E{reply.code}") == ("err", host.verdict), (host.text, reply)


def test_examples_cover_every_command_and_every_error_and_alarm() -> None:
    pairs = _answers()
    ok_verbs = {h.verb for h, r in pairs if r.kind == "ok"}
    assert ok_verbs == set(COMMANDS)
    device = [e for b in _blocks() for e in b if not isinstance(e, HostEntry | bytes)]
    errors = {m.code for m in device if isinstance(m, Reply) and m.kind == "err"}
    assert errors == set(range(1, 18))
    assert {m.code for m in device if isinstance(m, Alarm)} == {1, 2, 3}
    realtime = {e for b in _blocks() for e in b if isinstance(e, bytes)}
    assert realtime == set(REALTIME.values())
    kinds = {type(m).__name__ for m in device}
    assert kinds == {"Reply", "Keepalive", "Event", "Alarm", "Status"}


@pytest.mark.parametrize("code", range(1, 8))
def test_framing_and_table_errors_appear_as_host_lines(code: int) -> None:
    assert any(h.verdict == f"E{code}" for h, _ in _answers())
