"""codes.toml holds every code of PROTOCOL.md section 10 with its text; bad files are refused."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from protocol.codes import (
    AlarmCode,
    CodesFileError,
    ErrorCode,
    alarm_info,
    alarm_text,
    all_alarms,
    all_errors,
    error_info,
    error_text,
    parse_codes_toml,
)

SPEC = Path(__file__).resolve().parents[2] / "protocol" / "PROTOCOL.md"


def _section(title: str) -> str:
    text = SPEC.read_text(encoding="utf-8")
    start = text.index(f"\n## {title}")
    end = text.find("\n## ", start + 1)
    return text[start : end if end > 0 else None]


def _spec_codes() -> dict[str, str]:
    rows = re.findall(r"^\| ([EA][0-9]+) \| (.+?) \|$", _section("10. Codes"), re.M)
    return dict(rows)


def test_every_code_of_the_spec_has_its_text_in_codes_toml() -> None:
    spec = _spec_codes()
    assert len(spec) == 20
    ours = {c.label: c.text for c in (*all_errors(), *all_alarms())}
    assert ours == spec


def test_enums_match_the_codes_file() -> None:
    assert [c.number for c in all_errors()] == [int(c) for c in ErrorCode]
    assert [c.number for c in all_alarms()] == [int(c) for c in AlarmCode]
    for code in ErrorCode:
        assert error_info(code).name == code.name
    for alarm in AlarmCode:
        assert alarm_info(alarm).name == alarm.name


def test_texts_and_hints_are_non_empty_and_lookups_work() -> None:
    assert error_text(3) == "unknown command"
    assert alarm_text(2) == "host heartbeat lost"
    for info in (*all_errors(), *all_alarms()):
        assert info.hint.endswith(".") and len(info.hint) > 20


def test_unknown_code_gets_a_generic_entry_naming_it() -> None:
    assert "E99" in error_text(99)
    assert "A42" in alarm_text(42)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('[error.1]\nname="A"\ntext="b"\n', "exactly the keys"),
        ('[error.1]\nname="A"\ntext="b"\nhint="c"\nextra="d"\n', "exactly the keys"),
        ('[error.x]\nname="A"\ntext="b"\nhint="c"\n', "positive integer"),
        ('[error.1]\nname=""\ntext="b"\nhint="c"\n', "non-empty"),
        ('[warning.1]\nname="A"\ntext="b"\nhint="c"\n', "unknown section"),
    ],
)
def test_bad_codes_file_is_refused_with_the_place_named(text: str, message: str) -> None:
    with pytest.raises(CodesFileError, match=message):
        parse_codes_toml(text)
