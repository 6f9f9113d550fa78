"""CRC-16/CCITT-FALSE, the checksum of every protocol line (PROTOCOL.md 2.1).

Polynomial 0x1021, initial value 0xFFFF, no reflection, no final XOR.
Check value: ``crc16_ccitt_false(b"123456789") == 0x29B1``.
"""

from __future__ import annotations

POLYNOMIAL = 0x1021
INITIAL = 0xFFFF
CHECK_VALUE = 0x29B1


def _make_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ POLYNOMIAL) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_TABLE = _make_table()


def crc16_ccitt_false(data: bytes) -> int:
    """Return the CRC-16/CCITT-FALSE of ``data`` as an int in 0..0xFFFF."""
    crc = INITIAL
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ _TABLE[((crc >> 8) ^ byte) & 0xFF]
    return crc


def crc16_bitwise(data: bytes) -> int:
    """Bit-by-bit reference implementation, used to cross-check the table."""
    crc = INITIAL
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ POLYNOMIAL) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def crc_hex(data: bytes) -> str:
    """Return the CRC of ``data`` as the four upper-case hex digits sent on the wire."""
    return f"{crc16_ccitt_false(data):04X}"
