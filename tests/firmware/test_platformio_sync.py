"""firmware/Makefile and platformio.ini name the same sources and defines.

The Makefile is the offline build used here; platformio.ini serves people who
flash real boards. Both are parsed, and a mismatch fails with a diff.
"""

from __future__ import annotations

import configparser
import difflib
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
MAKEFILE = ROOT / "firmware" / "Makefile"
PLATFORMIO = ROOT / "platformio.ini"

# Defines the Makefile adds on its own: the C++ fix for Debian's core (not
# needed by PlatformIO's toolchain) and the build id, which platformio.ini
# computes with a shell command.
MAKEFILE_ONLY = {"-DDECIMAL_DIG=__DECIMAL_DIG__"}


def make_variable(text: str, name: str) -> list[str]:
    """Items of ``NAME := a b \\`` continued over backslash-ended lines."""
    match = re.search(rf"^{name}\s*:=(.*?)(?<!\\)$", text, re.MULTILINE | re.DOTALL)
    assert match, f"{MAKEFILE}: no '{name} :=' variable"
    return match.group(1).replace("\\\n", " ").split()


def platformio_config() -> configparser.ConfigParser:
    parser = configparser.ConfigParser(interpolation=None)
    parser.read(PLATFORMIO)
    assert parser.has_section("env:megaatmega2560"), f"{PLATFORMIO}: no [env:megaatmega2560]"
    return parser


def platformio_env() -> configparser.SectionProxy:
    return platformio_config()["env:megaatmega2560"]


def diff(a: list[str], b: list[str], a_name: str, b_name: str) -> str:
    return "\n".join(difflib.unified_diff(a, b, a_name, b_name, lineterm=""))


def test_same_sources() -> None:
    make_sources = sorted(Path(s).name for s in make_variable(MAKEFILE.read_text(), "SOURCES"))
    env = platformio_env()
    pio_sources = sorted(re.findall(r"\+<([^>]+)>", env["build_src_filter"]))
    assert make_sources == pio_sources, diff(
        make_sources, pio_sources, "Makefile", "platformio.ini"
    )
    on_disk = sorted(p.name for p in (ROOT / "firmware" / "src").glob("*.cpp"))
    assert make_sources == on_disk, diff(make_sources, on_disk, "Makefile", "firmware/src")


def test_same_defines() -> None:
    make_defines = sorted(make_variable(MAKEFILE.read_text(), "DEFINES"))
    env = platformio_env()
    pio_defines = sorted(
        flag
        for flag in env["build_flags"].split()
        if flag.startswith("-D") and "BUILD_ID" not in flag
    )
    wanted = sorted(set(make_defines) - MAKEFILE_ONLY)
    assert wanted == pio_defines, diff(wanted, pio_defines, "Makefile", "platformio.ini")
    assert "PAINTSCAN_BUILD_ID" in env["build_flags"]


def test_board_settings() -> None:
    env = platformio_env()
    assert env["platform"] == "atmelavr"
    assert env["board"] == "megaatmega2560"
    assert env["framework"] == "arduino"
    assert env["monitor_speed"] == "250000"
    assert platformio_config().get("platformio", "src_dir") == "firmware/src"
