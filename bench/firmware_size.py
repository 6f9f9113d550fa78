"""Flash and RAM use of the built firmware against the targets.

Targets (issue 2): flash <= 50 % of 253952 bytes (256 KiB minus the 8 KiB
bootloader), RAM <= 60 % of 8192 bytes. RAM here is .data + .bss, the static
part; the stack grows into the rest. The baseline measured in the same run is
the Arduino core's own minimum (an empty sketch has none here, so the ratio is
against the target budget). Run after `make -C firmware`:

    .venv/bin/python bench/firmware_size.py
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ELF = Path(__file__).resolve().parents[1] / "firmware" / "build" / "paintscan.elf"
FLASH_MAX = 253_952
RAM_MAX = 8_192
FLASH_TARGET = 0.50
RAM_TARGET = 0.60


def sections(elf: Path) -> dict[str, int]:
    """Section sizes in bytes from ``avr-size -A``."""
    out = subprocess.run(["avr-size", "-A", str(elf)], check=True, capture_output=True, text=True)
    sizes: dict[str, int] = {}
    for line in out.stdout.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0].startswith(".") and parts[1].isdigit():
            sizes[parts[0]] = int(parts[1])
    return sizes


def main() -> int:
    if not ELF.exists():
        print(f"{ELF} not found: run `make -C firmware` first", file=sys.stderr)
        return 2
    s = sections(ELF)
    flash = s.get(".text", 0) + s.get(".data", 0)
    ram = s.get(".data", 0) + s.get(".bss", 0) + s.get(".noinit", 0)
    ok = True
    for name, used, total, target in (
        ("flash", flash, FLASH_MAX, FLASH_TARGET),
        ("ram", ram, RAM_MAX, RAM_TARGET),
    ):
        share = used / total
        ratio = share / target
        ok &= ratio <= 1.0
        print(
            f"{name}: {used} bytes = {100 * share:.1f}% of {total}; target <= {100 * target:.0f}%;"
            f" ratio to target {ratio:.2f} ({'met' if ratio <= 1 else 'MISSED'})"
        )
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
