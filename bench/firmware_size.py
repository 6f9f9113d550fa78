"""Flash and RAM use of the built firmware against the targets and a baseline.

Targets (issue 2): flash <= 50 % of 253952 bytes (256 KiB minus the 8 KiB
bootloader), RAM <= 60 % of 8192 bytes. RAM is .data + .bss + .noinit, the
static part; the stack grows into the rest. The baseline, built in the same
run (``make -C firmware baseline``), is the smallest sketch with the same core,
flags and UART buffers (Serial at 250000 baud), so the ratio shows what the
firmware itself adds. Run after ``make -C firmware``::

    .venv/bin/python bench/firmware_size.py
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

FIRMWARE = Path(__file__).resolve().parents[1] / "firmware"
ELF = FIRMWARE / "build" / "paintscan.elf"
BASELINE_ELF = FIRMWARE / "build" / "baseline.elf"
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


def usage(elf: Path) -> tuple[int, int]:
    """(flash, ram) in bytes: .text + .data, and .data + .bss + .noinit."""
    s = sections(elf)
    flash = s.get(".text", 0) + s.get(".data", 0)
    ram = s.get(".data", 0) + s.get(".bss", 0) + s.get(".noinit", 0)
    return flash, ram


def main() -> int:
    if not ELF.exists():
        print(f"{ELF} not found: run `make -C firmware` first", file=sys.stderr)
        return 2
    subprocess.run(["make", "-s", "-C", str(FIRMWARE), "baseline"], check=True, capture_output=True)
    flash, ram = usage(ELF)
    base_flash, base_ram = usage(BASELINE_ELF)
    ok = True
    print("firmware_size: firmware/build/paintscan.elf (baseline: core + Serial sketch)")
    for name, used, base, total, target in (
        ("flash", flash, base_flash, FLASH_MAX, FLASH_TARGET),
        ("ram", ram, base_ram, RAM_MAX, RAM_TARGET),
    ):
        share = used / total
        ratio = share / target
        ok &= ratio <= 1.0
        print(
            f"{name:5}: {used:6d} bytes = {100 * share:4.1f}% of {total}"
            f" (target <= {100 * target:.0f}%, ratio to target {ratio:.2f});"
            f" baseline {base} bytes, ratio {used / base:.1f}x"
        )
    print(f"targets met: {'yes' if ok else 'no'}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
