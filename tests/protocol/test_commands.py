"""The command table in commands.py agrees with PROTOCOL.md sections 5, 7 and 7.4."""

from __future__ import annotations

import re
from pathlib import Path

from protocol.commands import (
    CFG_KEYS,
    COMMANDS,
    SEQ_OPS,
    check_request,
    is_long,
    parse_int,
    parse_mdeg,
)

SPEC = Path(__file__).resolve().parents[2] / "protocol" / "PROTOCOL.md"


def _section(title: str) -> str:
    text = SPEC.read_text(encoding="utf-8")
    head = re.search(rf"^##+ {re.escape(title)}$", text, re.M)
    assert head is not None, title
    end = re.compile(r"^##+ ", re.M).search(text, head.end())
    return text[head.end() : end.start() if end else None]


def test_verbs_long_flags_and_reply_fields_match_section_7() -> None:
    row = r"^\| `([A-Z]+)` \| (.*?) \| (yes|no|`RUN` only) \| (.*?) \|$"
    rows = re.findall(row, _section("7. Commands"), re.M)
    assert [r[0] for r in rows] == list(COMMANDS)
    for verb, _args, long_text, fields_text in rows:
        spec = COMMANDS[verb]
        assert spec.long == (long_text == "yes"), verb
        documented = " ".join(re.findall(r"`([a-z_0-9 ]+)`", fields_text)).split()
        if verb == "STATUS":
            documented = _status_fields()
        if verb != "SEQ":
            assert documented == list(spec.reply_fields), verb


def _status_fields() -> list[str]:
    text = _section("8. Status fields")
    return [f for f in re.findall(r"`([a-z]+)`", text.split("carry:")[1]) if f != "t"]


def test_long_requests_are_those_of_section_5() -> None:
    listed = re.search(r"everything except (.*?)\)", _section("5. Timeouts and retries"), re.S)
    assert listed is not None
    words = re.findall(r"`([A-Z ]+)`", listed.group(1))
    assert sorted(words) == sorted(["HOME", "MOVE", "POL", "SHUT", "TRIG", "SEQ RUN"])
    for verb in COMMANDS:
        assert is_long(verb) == (verb in words), verb
    assert is_long("SEQ", ("RUN",)) and not is_long("SEQ", ("CLR",))


def test_seq_steps_match_section_7_3() -> None:
    steps = re.findall(r"^\| `([A-Z]+)( [^`]*)?` \|", _section("7.3 Sequences"), re.M)
    assert sorted(s[0] for s in steps) == sorted(op for op in SEQ_OPS if op not in ("CLR", "RUN"))


def test_cfg_keys_match_section_7_4() -> None:
    row = r"^\| `([a-z_]+)`(?:, `([a-z_]+)`)? \| (\S+) \| ([0-9]+) \| ([0-9]+)–([0-9]+) \|$"
    rows = re.findall(row, _section("7.4 Configuration keys (`CFG`)"), re.M)
    documented = {}
    for first, second, _unit, default, lo, hi in rows:
        for name in filter(None, (first, second)):
            documented[name] = (int(default), int(lo), int(hi))
    assert documented == {k.name: (k.default, k.lo, k.hi) for k in CFG_KEYS.values()}


def test_value_parsers() -> None:
    assert parse_int("-0") == 0 and parse_int("007") == 7 and parse_int("1.0") is None
    assert parse_mdeg("359.999") == 359_999 and parse_mdeg("0.5") == 500
    assert parse_mdeg("-0.001") == -1 and parse_mdeg("1.2345") is None and parse_mdeg(".5") is None


def test_check_order_first_failing_argument_decides_then_missing() -> None:
    assert check_request("MOVE", ("X=ABC", "Q=1")) == 6
    assert check_request("MOVE", ("Q=1", "X=ABC")) == 7
    assert check_request("SHUT", ("C=9",)) == 6
    assert check_request("SHUT", ("C=4",)) == 5
    assert check_request("CFG", ("V=1",)) == 5
    assert check_request("CFG", ("V=1", "K=VMAX")) == 6
    assert check_request("CFG", ("V=1000", "K=VMAX")) == 0
