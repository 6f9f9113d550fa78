"""Every host-line vector gives its verdict, id, verb and args (parser and splitter)."""

from __future__ import annotations

import pytest

from protocol.codec import (
    REALTIME_BYTES,
    HostLine,
    HostStreamSplitter,
    LineError,
    OverlongLine,
    parse_host_line,
)
from protocol.vector_files import VectorRecord, read_records, unescape, vectors_dir

RECORDS = list(read_records(vectors_dir() / "host_lines.tsv", 5))


def _verdict(line: bytes) -> tuple[str, int, str, str]:
    try:
        request = parse_host_line(line)
    except LineError as exc:
        return f"E{exc.code}", exc.id, "-", "-"
    return "OK", request.id, request.verb, " ".join(request.args) or "-"


@pytest.mark.parametrize("record", RECORDS, ids=[r.where for r in RECORDS])
def test_parser_and_splitter_give_the_vector_verdict(record: VectorRecord) -> None:
    line, verdict, id_text, verb, args = record.fields
    data = unescape(line)
    assert _verdict(data) == (verdict, int(id_text), verb, args)
    if any(b in REALTIME_BYTES for b in data):
        return  # the splitter pulls real-time bytes out before the parser sees them
    out = HostStreamSplitter().feed(data + b"\n")
    assert len(out) == 1
    item = out[0]
    if record.fields[1] == "E2":
        assert isinstance(item, OverlongLine)
    else:
        assert isinstance(item, HostLine)
        assert _verdict(item.line) == (record.fields[1], int(record.fields[2]), *record.fields[3:])


def test_vectors_cover_every_framing_and_table_error() -> None:
    verdicts = {r.fields[1] for r in RECORDS}
    assert {"OK", "E1", "E2", "E3", "E4", "E5", "E6", "E7"} <= verdicts
    assert len(RECORDS) >= 150


def test_vectors_have_every_verb_valid_with_and_without_id_and_crc() -> None:
    from protocol.commands import COMMANDS

    ok = [r for r in RECORDS if r.fields[1] == "OK"]
    for verb in COMMANDS:
        mine = [unescape(r.fields[0]) for r in ok if r.fields[3] == verb]
        assert any(b"*" in ln for ln in mine), verb
        assert any(b"*" not in ln for ln in mine), verb
        assert any(int(r.fields[2]) > 0 for r in ok if r.fields[3] == verb), verb
        assert any(int(r.fields[2]) == 0 for r in ok if r.fields[3] == verb), verb


def test_lines_at_the_length_limit() -> None:
    lengths = {
        len(unescape(r.fields[0]).replace(b"\r", b"")): r.fields[1]
        for r in RECORDS
        if len(unescape(r.fields[0]).replace(b"\r", b"")) in (58, 59, 60, 61)
    }
    assert lengths[59] == "OK" and lengths[60] == "E2" and lengths[61] == "E2"


def test_the_generated_vectors_are_up_to_date_with_make_vectors() -> None:
    from protocol.make_vectors import KEEP_MARKER, device_records, host_records

    host = (vectors_dir() / "host_lines.tsv").read_text(encoding="ascii").split("\n")
    generated = [ln for ln in host[: host.index(KEEP_MARKER)] if ln and not ln.startswith("#")]
    assert generated == host_records()
    device = (vectors_dir() / "device_lines.tsv").read_text(encoding="ascii").split("\n")
    assert [ln for ln in device if ln and not ln.startswith("#")] == device_records()
