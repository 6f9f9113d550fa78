"""Every device-line vector decodes to its kind and fields, or is rejected."""

from __future__ import annotations

import pytest

from protocol.codec import DeviceLineError, encode_device_message, parse_device_line
from protocol.messages import Alarm, DeviceMessage, Event, Keepalive, Reply, Status
from protocol.vector_files import VectorRecord, read_records, unescape, vectors_dir

RECORDS = list(read_records(vectors_dir() / "device_lines.tsv", 3))


def _kind_and_fields(msg: DeviceMessage) -> tuple[str, str]:
    kind: str
    if isinstance(msg, Reply):
        kind = msg.kind
        head: list[tuple[str, object]] = [("id", msg.id)]
        if msg.kind == "err":
            head.append(("code", msg.code))
    elif isinstance(msg, Keepalive):
        kind, head = "ka", [("id", msg.id), ("t", msg.t_us)]
    elif isinstance(msg, Event):
        kind, head = "ev", [("seq", msg.seq), ("t", msg.t_us), ("name", msg.name)]
    elif isinstance(msg, Alarm):
        kind, head = "al", [("seq", msg.seq), ("t", msg.t_us), ("code", msg.code)]
    else:
        assert isinstance(msg, Status)
        kind, head = "st", [("t", msg.t_us)]
    pairs = [f"{k}={v}" for k, v in head] + [f"{k}={v}" for k, v in msg.fields.items()]
    return kind, " ".join(pairs)


@pytest.mark.parametrize("record", RECORDS, ids=[r.where for r in RECORDS])
def test_device_line_decodes_as_the_vector_says(record: VectorRecord) -> None:
    line, kind, fields = record.fields
    data = unescape(line)
    if kind == "BAD":
        with pytest.raises(DeviceLineError):
            parse_device_line(data)
        return
    msg = parse_device_line(data)
    assert _kind_and_fields(msg) == (kind, fields)
    assert encode_device_message(msg) == data + b"\n"  # good vectors are canonical


def test_device_vectors_cover_every_kind_good_and_bad() -> None:
    kinds = {r.fields[1] for r in RECORDS}
    assert kinds == {"ok", "err", "ka", "ev", "al", "st", "BAD"}
    bad_kinds = {unescape(r.fields[0])[:3] for r in RECORDS if r.fields[1] == "BAD"}
    for prefix in (b"ok ", b"err", b"ka ", b"ev ", b"al ", b"st*"):
        assert prefix in bad_kinds


def test_lowercase_crc_hex_is_accepted_from_a_device() -> None:
    lines = (encode_device_message(Reply("ok", i, 0, {"x": "1"}))[:-1] for i in range(1, 99))
    line = next(ln for ln in lines if any(c in b"ABCDEF" for c in ln[-4:]))
    body, crc = line.split(b"*")
    assert parse_device_line(body + b"*" + crc.lower()) == parse_device_line(line)


def test_cr_before_lf_is_ignored() -> None:
    line = encode_device_message(Status(5, {"state": "IDLE"}))[:-1]
    assert parse_device_line(line + b"\r") == Status(5, {"state": "IDLE"})
