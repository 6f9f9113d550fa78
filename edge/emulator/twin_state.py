"""Persistent and per-boot state of the twin: boot counter, reset cause, config.

The boot counter stands for the Mega's EEPROM: it lives in a small JSON state
file so that a reset (or a restart of the emulator) increments it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from protocol.commands import CFG_KEYS

FW_VERSION = "0.1.0"
BUILD_ID = f"twin-{FW_VERSION}"
BOARD = "TWIN"
CAPS = "XY,POL,LED,PROJ,CAM3,DIST2,SEQ24,HB,CRC"


class TwinStateError(Exception):
    """The twin's state file cannot be read or written."""


@dataclass(frozen=True)
class BootRecord:
    """What the board knows right after a boot."""

    boot: int
    reset_cause: str


def next_boot(state_file: Path, reset_cause: str) -> BootRecord:
    """Increment the boot counter stored in ``state_file`` and return the new boot.

    A missing file starts the count at 1 (a fresh EEPROM reads as 0).
    """
    boot = 0
    if state_file.exists():
        try:
            boot = int(json.loads(state_file.read_text())["boot"])
        except (ValueError, KeyError, TypeError) as exc:
            raise TwinStateError(f"{state_file}: bad twin state ({exc})") from exc
    boot = boot % 0xFFFFFFFF + 1
    try:
        state_file.write_text(json.dumps({"boot": boot}) + "\n")
    except OSError as exc:
        raise TwinStateError(f"{state_file}: cannot write twin state ({exc})") from exc
    return BootRecord(boot=boot, reset_cause=reset_cause)


def default_config() -> dict[str, int]:
    """The CFG keys at their boot defaults, by lower-case name (PROTOCOL.md 7.4)."""
    return {k.name: k.default for k in CFG_KEYS.values()}
