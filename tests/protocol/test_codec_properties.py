"""Property tests: encode/parse round trips and splitter invariants under any chunking."""

from __future__ import annotations

import contextlib
import itertools

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.codec import (
    MAX_HOST_LINE,
    REALTIME_BYTES,
    DeviceLineError,
    DeviceStreamSplitter,
    HostInput,
    HostLine,
    HostStreamSplitter,
    LineError,
    OverlongLine,
    RealtimeByte,
    encode_device_message,
    encode_request,
    next_request_id,
    parse_device_line,
    parse_host_line,
)
from protocol.commands import CFG_KEYS, COMMANDS, SEQ_OPS, ArgSpec, ValueKind
from protocol.messages import Alarm, DeviceMessage, Event, Keepalive, Reply, Request, Status


def _value(spec: ArgSpec) -> st.SearchStrategy[str]:
    if spec.kind is ValueKind.INT:
        return st.sampled_from(spec.ranges).flatmap(lambda r: st.integers(*r)).map(str)
    if spec.kind is ValueKind.MDEG:
        return st.integers(0, 359_999).map(lambda m: f"{m // 1000}.{m % 1000:03d}")
    if spec.kind is ValueKind.AXES:
        return st.permutations("XYP").flatmap(
            lambda p: st.integers(1, 3).map(lambda n: "".join(p[:n]))
        )
    return st.sampled_from(spec.choices)


@st.composite
def valid_requests(draw: st.DrawFn) -> Request:
    verb = draw(st.sampled_from(sorted(COMMANDS)))
    spec = COMMANDS[verb]
    head: list[str] = []
    specs = spec.args
    one_of = spec.one_of
    if spec.ops:
        op = draw(st.sampled_from(sorted(SEQ_OPS)))
        head, specs, one_of = [op], SEQ_OPS[op].args, SEQ_OPS[op].one_of
    chosen = [a for a in specs if a.required or draw(st.booleans())]
    if one_of and not any(a.key in one_of for a in chosen):
        chosen.append(next(a for a in specs if a.key == one_of[0]))
    args = []
    cfg_key = None
    for a in chosen:
        if a.kind is ValueKind.CFG_VALUE:
            continue
        value = draw(_value(a))
        cfg_key = value if a.key == "K" else cfg_key
        args.append(f"{a.key}={value}")
    if verb == "CFG" and cfg_key is not None and draw(st.booleans()):
        key = CFG_KEYS[cfg_key]
        args.append(f"V={draw(st.integers(key.lo, key.hi))}")
    args = draw(st.permutations(args))
    return Request(draw(st.integers(0, 65535)), verb, (*head, *args))


@settings(max_examples=50)
@given(valid_requests(), st.booleans())
def test_valid_requests_round_trip(request: Request, crc: bool) -> None:
    if not crc:  # a person's line: no id, no CRC
        request = Request(0, request.verb, request.args)
    line = encode_request(request.id, request.verb, *request.args, crc=crc)
    assert len(line) <= MAX_HOST_LINE and line.endswith(b"\n")
    assert parse_host_line(line[:-1]) == request


@settings(max_examples=50)
@given(valid_requests())
def test_lower_case_and_extra_spaces_parse_the_same(request: Request) -> None:
    request = Request(0, request.verb, request.args)
    line = encode_request(0, request.verb, *request.args, crc=False)[:-1]
    sloppy = b"  " + line.lower().replace(b" ", b"  ") + b" \r"
    if len(sloppy.replace(b"\r", b"")) < MAX_HOST_LINE:
        assert parse_host_line(sloppy) == request


@settings(max_examples=50)
@given(valid_requests(), st.data())
def test_a_corrupted_crc_line_is_never_accepted_as_another_request(
    request: Request, data: st.DataObject
) -> None:
    line = bytearray(encode_request(request.id, request.verb, *request.args)[:-1])
    index = data.draw(st.integers(0, len(line) - 1))
    line[index] = data.draw(st.integers(0x20, 0x7E).filter(lambda b: b != line[index]))
    try:
        parsed = parse_host_line(bytes(line))
    except LineError as exc:
        assert exc.code in (1, 2, 3, 4, 5, 6, 7)
        if exc.code in (1, 2, 4):
            assert exc.id == 0
        return
    # A change that survives the CRC can only be a case or spacing change.
    assert parsed == request


@settings(max_examples=50)
@given(st.binary(max_size=80))
def test_parse_host_line_only_raises_line_error(line: bytes) -> None:
    try:
        parse_host_line(line)
    except LineError as exc:
        assert 1 <= exc.code <= 7 and 0 <= exc.id <= 65535


@settings(max_examples=50)
@given(st.binary(max_size=300))
def test_parse_device_line_only_raises_device_line_error(line: bytes) -> None:
    with contextlib.suppress(DeviceLineError):
        parse_device_line(line)


_keys = st.from_regex(r"[a-z][a-z0-9_]{0,7}", fullmatch=True)
_values = st.from_regex(r"[A-Za-z0-9_,.\-+/:]{1,12}", fullmatch=True)
_fields = st.dictionaries(_keys, _values, max_size=6)
_t = st.integers(0, 2**64 - 1)
_seq = st.integers(1, 65535)

device_messages: st.SearchStrategy[DeviceMessage] = st.one_of(
    st.builds(Reply, st.just("ok"), st.integers(0, 65535), st.just(0), _fields),
    st.builds(Reply, st.just("err"), st.integers(0, 65535), st.integers(1, 99), _fields),
    st.builds(Keepalive, st.integers(0, 65535), _t, _fields),
    st.builds(Event, _seq, _t, st.from_regex(r"[A-Z][A-Z0-9_]{0,9}", fullmatch=True), _fields),
    st.builds(Alarm, _seq, _t, st.integers(1, 99), _fields),
    st.builds(Status, _t, _fields),
)


@settings(max_examples=50)
@given(device_messages)
def test_device_messages_round_trip(msg: DeviceMessage) -> None:
    line = encode_device_message(msg)
    assert line.endswith(b"\n") and b"\r" not in line
    assert parse_device_line(line[:-1]) == msg


def _feed_in_chunks(splitter: HostStreamSplitter, data: bytes, cuts: list[int]) -> list[HostInput]:
    out: list[HostInput] = []
    points = sorted({c % (len(data) + 1) for c in cuts} | {0, len(data)})
    for a, b in itertools.pairwise(points):
        out += splitter.feed(data[a:b])
        assert splitter.pending <= MAX_HOST_LINE - 1
    return out


_host_stream = st.lists(
    st.one_of(
        st.binary(max_size=70),
        st.sampled_from([b"\n", b"\r\n", b"?", b"!", b"~", b"\x18", b"N1 PING*"]),
    ),
    max_size=30,
).map(b"".join)


@settings(max_examples=50)
@given(_host_stream, st.lists(st.integers(0, 10_000), max_size=20))
def test_host_splitter_is_independent_of_chunking(data: bytes, cuts: list[int]) -> None:
    whole = HostStreamSplitter().feed(data)
    assert _feed_in_chunks(HostStreamSplitter(), data, cuts) == whole
    assert _feed_in_chunks(HostStreamSplitter(), data, list(range(len(data)))) == whole


@settings(max_examples=50)
@given(_host_stream)
def test_host_splitter_pulls_out_every_realtime_byte_and_never_passes_cr(data: bytes) -> None:
    out = HostStreamSplitter().feed(data)
    realtime = [o.byte for o in out if isinstance(o, RealtimeByte)]
    assert realtime == [bytes((b,)) for b in data if b in REALTIME_BYTES]
    for item in out:
        if isinstance(item, HostLine):
            assert item.line and len(item.line) <= MAX_HOST_LINE - 1
            assert not any(b in REALTIME_BYTES or b in b"\r\n" for b in item.line)


@settings(max_examples=50)
@given(st.binary(max_size=120).filter(lambda b: not any(c in REALTIME_BYTES for c in b)))
def test_host_splitter_line_verdicts_match_parser(body: bytes) -> None:
    out = HostStreamSplitter().feed(body.replace(b"\n", b"") + b"\n")
    stripped = body.replace(b"\n", b"").replace(b"\r", b"")
    if not stripped:
        assert out == []
    elif len(stripped) > MAX_HOST_LINE - 1:
        assert out == [OverlongLine()]
    else:
        assert out == [HostLine(stripped)]


def test_ctrl_x_discards_the_half_received_line() -> None:
    out = HostStreamSplitter().feed(b"N1 MOV\x18N2 PING\n")
    assert out == [RealtimeByte(b"\x18"), HostLine(b"N2 PING")]
    out = HostStreamSplitter().feed(b"A" * 80 + b"\x18PING\n")
    assert out == [RealtimeByte(b"\x18"), HostLine(b"PING")]


def test_realtime_bytes_come_out_in_order_with_lines() -> None:
    out = HostStreamSplitter().feed(b"N1 P?ING\n!~")
    assert out == [
        RealtimeByte(b"?"),
        HostLine(b"N1 PING"),
        RealtimeByte(b"!"),
        RealtimeByte(b"~"),
    ]


@settings(max_examples=25)
@given(st.lists(device_messages, max_size=5), st.lists(st.integers(0, 5000), max_size=20))
def test_device_splitter_returns_the_same_lines_under_any_chunking(
    msgs: list[DeviceMessage], cuts: list[int]
) -> None:
    data = b"".join(encode_device_message(m).replace(b"\n", b"\r\n") for m in msgs)
    splitter = DeviceStreamSplitter()
    points = sorted({c % (len(data) + 1) for c in cuts} | {0, len(data)})
    lines: list[bytes] = []
    for a, b in itertools.pairwise(points):
        lines += splitter.feed(data[a:b])
    assert [parse_device_line(ln) for ln in lines] == msgs


def test_device_splitter_bounds_a_runaway_line() -> None:
    splitter = DeviceStreamSplitter()
    for _ in range(100):
        assert splitter.feed(b"x" * 1000) == []
    (line,) = splitter.feed(b"\n")
    with pytest.raises(DeviceLineError, match="bytes"):
        parse_device_line(line)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ((70000, "PING"), "outside"),
        ((-1, "PING"), "outside"),
        ((1, "MOVE", "X=1 Y=2"), "bad token"),
        ((1, "MOVE", ""), "bad token"),
        ((1, "MOVE", "X=1*5"), "bad token"),
        ((1, "SEQ", "SHUT", "C=7", "D=600000", "X=" + "9" * 30), "over 60"),
    ],
)
def test_encode_request_refuses_bad_lines(args: tuple[object, ...], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        encode_request(*args)  # type: ignore[arg-type]


def test_encode_request_at_the_limit() -> None:
    assert len(encode_request(65535, "SEQ", "SHUT", "C=7", "D=600000", crc=True)) < 60
    assert len(encode_request(1, "MOVE", "X=" + "1" * 44)) == 60
    with pytest.raises(ValueError, match="over 60"):
        encode_request(1, "MOVE", "X=" + "1" * 45)


def test_encode_request_refuses_an_id_without_crc() -> None:
    with pytest.raises(ValueError, match="needs a CRC"):
        encode_request(5, "PING", crc=False)
    assert encode_request(0, "PING", crc=False) == b"PING\n"


def test_ids_wrap_from_65535_to_1() -> None:
    assert next_request_id(1) == 2
    assert next_request_id(65535) == 1
    assert next_request_id(0) == 1
