"""The firmware's C++ command and CFG tables agree with protocol/commands.py.

host_lines.tsv pins the verdicts; this pins what the vectors cannot show: the
verb order of HELLO's ``cmds=`` and every CFG key's default and range.
"""

from __future__ import annotations

import re
from pathlib import Path

from protocol.commands import CFG_KEYS, COMMANDS

SRC = Path(__file__).resolve().parents[2] / "firmware" / "src"


def test_verbs_in_table_order() -> None:
    text = (SRC / "cmd_table.cpp").read_text()
    block = text[text.index("kCommands[V_COUNT]") :]
    block = block[: block.index("};")]
    verbs = re.findall(r'\{"([A-Z]+)"', block)
    assert verbs == list(COMMANDS), f"firmware {verbs} != protocol {list(COMMANDS)}"


def test_cfg_keys_defaults_and_ranges() -> None:
    text = (SRC / "config.cpp").read_text()
    rows = re.findall(r'\{"([a-z_]+)",\s*(-?\d+),\s*(-?\d+),\s*(-?\d+)\}', text)
    firmware = {name: (int(d), int(lo), int(hi)) for name, d, lo, hi in rows}
    protocol = {k.name: (k.default, k.lo, k.hi) for k in CFG_KEYS.values()}
    assert firmware == protocol
