"""CRC-16/CCITT-FALSE against its check value, the vectors and a bitwise reference."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from protocol.crc import CHECK_VALUE, crc16_bitwise, crc16_ccitt_false, crc_hex
from protocol.vector_files import read_records, unescape, vectors_dir


def test_check_value_of_123456789_is_29b1() -> None:
    assert CHECK_VALUE == 0x29B1
    assert crc16_ccitt_false(b"123456789") == 0x29B1
    assert crc_hex(b"123456789") == "29B1"


def test_crc_vectors_match_the_codec() -> None:
    records = list(read_records(vectors_dir() / "crc.tsv", 2))
    assert any(unescape(r.fields[0]) == b"123456789" for r in records)
    for record in records:
        data, want = unescape(record.fields[0]), record.fields[1]
        assert len(want) == 4 and want == want.upper(), record.where
        assert crc_hex(data) == want, record.where


def test_crc_of_empty_input_is_the_initial_value() -> None:
    assert crc16_ccitt_false(b"") == 0xFFFF


@given(st.binary(max_size=300))
def test_table_crc_equals_bitwise_reference(data: bytes) -> None:
    assert crc16_ccitt_false(data) == crc16_bitwise(data)


@given(st.binary(min_size=1, max_size=60), st.integers(0, 7), st.data())
def test_any_single_bit_flip_changes_the_crc(data: bytes, bit: int, draw: st.DataObject) -> None:
    index = draw.draw(st.integers(0, len(data) - 1))
    flipped = bytearray(data)
    flipped[index] ^= 1 << bit
    assert crc16_ccitt_false(bytes(flipped)) != crc16_ccitt_false(data)
