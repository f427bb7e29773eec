"""gateway.network.e2e at its edges: the defaults and the exact results that mutation
testing (tools/mutation.py) found unchecked."""

from __future__ import annotations

import pytest

from gateway.network import e2e

PAYLOAD = bytes([0x00, 0x13, 0x37, 0x42, 0x99, 0xA5, 0x5A, 0xFF])


def _bitwise(data: bytes, register: int = 0xFF) -> int:
    for byte in data:
        register ^= byte
        for _ in range(8):
            register = ((register << 1) ^ 0x1D) & 0xFF if register & 0x80 else register << 1
    return register ^ 0xFF


def test_the_crc_byte_is_byte_0_by_default() -> None:
    data_id = 0x0123
    expected = _bitwise(bytes([0x23, 0x01]) + PAYLOAD[1:])
    assert e2e.compute_crc(data_id, PAYLOAD) == expected
    assert e2e.crc_from_register(e2e.data_id_register(data_id), PAYLOAD) == expected
    protected = e2e.protect(data_id, PAYLOAD)
    assert protected[0] == expected and protected[1:] == PAYLOAD[1:]
    assert e2e.check_crc(data_id, protected) is True
    # the default is byte 0, not byte 1: a frame protected at byte 1 fails the default check
    at_1 = e2e.protect(data_id, PAYLOAD, 1)
    assert e2e.check_crc(data_id, at_1, 1) is True
    assert e2e.check_crc(data_id, at_1) is (at_1[0] == e2e.compute_crc(data_id, at_1))


@pytest.mark.parametrize(
    ("data", "crc_byte", "expected"),
    [
        (b"", 0, False),  # no byte to hold the CRC
        (PAYLOAD, -1, False),  # below the frame
        (PAYLOAD, 8, False),  # one past the last byte
        (PAYLOAD, 9, False),
    ],
)
def test_a_crc_byte_outside_the_frame_is_false_not_falsy(data, crc_byte, expected) -> None:
    assert e2e.check_crc(0x10, data, crc_byte) is expected


@pytest.mark.parametrize("crc_byte", [0, 7])
def test_a_crc_byte_at_either_end_of_the_frame_is_checked(crc_byte) -> None:
    protected = e2e.protect(0x10, PAYLOAD, crc_byte)
    assert e2e.check_crc(0x10, protected, crc_byte) is True
    broken = bytearray(protected)
    broken[crc_byte] ^= 0x01
    assert e2e.check_crc(0x10, bytes(broken), crc_byte) is False


def test_the_counter_is_four_bits() -> None:
    assert e2e.COUNTER_BITS == 4 and e2e.COUNTER_MODULO == 16
    assert e2e.counter_delta(0, 1) == 15 and e2e.counter_delta(15, 0) == 15
