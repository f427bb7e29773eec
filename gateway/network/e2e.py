"""End-to-end protection of the crane's frames, in the manner of AUTOSAR E2E profile 1.

Pure python: no bus, no clock, no cantools. The codec (shell) uses it to protect what we
send, the validator (core) to check what we receive.

The scheme (docs/network.md has the table of data IDs):

- CRC: CRC-8 SAE J1850 (polynomial 0x1D, not reflected, initial value 0xFF, final
  xor 0xFF; check value of ``b"123456789"`` = 0x4B), computed over

      data ID low byte, data ID high byte, then every payload byte except the CRC byte,
      in increasing byte order (for our DBC: bytes 1..DLC-1, the CRC sits in byte 0).

  The 16-bit data ID is per message (DBC attribute ``E2EDataID``) and is never sent: a
  frame that carries another message's payload, or a frame from a node configured for a
  different network, fails the CRC. This is profile 1's ``DATAID_BOTH`` mode.
- Counter: a 4-bit alive counter, +1 modulo 16 per transmitted frame. Unlike profile 1
  (0..14, 15 reserved) all sixteen values are used.
"""

from __future__ import annotations

from collections.abc import Iterable

POLY = 0x1D
INIT = 0xFF
XOR_OUT = 0xFF
#: The alive counter's width in bits (the DBC's Counter signal must be this wide) and the
#: number of its values.
COUNTER_BITS = 4
COUNTER_MODULO = 1 << COUNTER_BITS


def _make_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        reg = byte
        for _ in range(8):
            reg = ((reg << 1) ^ POLY) & 0xFF if reg & 0x80 else (reg << 1) & 0xFF
        table.append(reg)
    return tuple(table)


_TABLE: tuple[int, ...] = _make_table()


def crc8_update(register: int, data: Iterable[int]) -> int:
    """Feed ``data`` into a CRC-8 SAE J1850 shift register; no final xor (for chaining)."""
    table = _TABLE
    for byte in data:
        register = table[register ^ byte]
    return register


def crc8_j1850(data: Iterable[int], register: int = INIT) -> int:
    """CRC-8 SAE J1850 of ``data`` (init 0xFF, xor-out 0xFF); of ``b"123456789"`` it is 0x4B."""
    return crc8_update(register, data) ^ XOR_OUT


def data_id_register(data_id: int) -> int:
    """The CRC register after the data ID (low byte, then high byte): a per-message constant.

    Precompute it once per message; :func:`crc_from_register` then covers only the payload.
    """
    if not 0 <= data_id <= 0xFFFF:
        raise ValueError(f"E2E data ID {data_id!r} outside 0..65535")
    return _TABLE[_TABLE[INIT ^ (data_id & 0xFF)] ^ (data_id >> 8)]


def crc_from_register(register: int, data: bytes | bytearray, crc_byte: int = 0) -> int:
    """The E2E CRC of ``data`` (all bytes except ``data[crc_byte]``), starting from ``register``."""
    table = _TABLE
    for byte in data[:crc_byte]:
        register = table[register ^ byte]
    for byte in data[crc_byte + 1 :]:
        register = table[register ^ byte]
    return register ^ XOR_OUT


def compute_crc(data_id: int, data: bytes | bytearray, crc_byte: int = 0) -> int:
    """The E2E CRC of a frame's payload: over the data ID and every byte but ``crc_byte``."""
    return crc_from_register(data_id_register(data_id), data, crc_byte)


def check_crc(data_id: int, data: bytes | bytearray, crc_byte: int = 0) -> bool:
    """True when ``data[crc_byte]`` holds the E2E CRC of the rest of ``data``."""
    if not 0 <= crc_byte < len(data):
        return False
    return data[crc_byte] == compute_crc(data_id, data, crc_byte)


def protect(data_id: int, data: bytes | bytearray, crc_byte: int = 0) -> bytes:
    """``data`` with the E2E CRC written into ``data[crc_byte]`` (the counter is set before)."""
    out = bytearray(data)
    out[crc_byte] = compute_crc(data_id, out, crc_byte)
    return bytes(out)


def next_counter(counter: int) -> int:
    """The alive counter that follows ``counter`` (modulo ``COUNTER_MODULO``)."""
    return (counter + 1) % COUNTER_MODULO


def counter_delta(new: int, old: int) -> int:
    """How far the counter advanced from ``old`` to ``new``, 0..15 (0 = repeated, 1 = in order)."""
    return (new - old) % COUNTER_MODULO
