"""E2E protection of SPEC §8.2: CRC-8/AUTOSAR over the Data ID and the payload.

The CRC comes from `fastcrc` (a maintained binding of the Rust `crc` crate's
catalogue), not from a table of our own; the tests pin it to the catalogue's
check value and to an independent bitwise CRC.  It was chosen for speed
among the maintained libraries (anycrc, and the pure-Python crccheck and crc,
are slower), which matters at four CRCs per lockstep tick; `clutch-ilc bench`
reports the codec's cost per frame.
"""
from __future__ import annotations

from fastcrc import crc8 as _fastcrc8

#: CRC-8/AUTOSAR: width 8, poly 0x2F, init 0xFF, no reflection, final XOR 0xFF.
#: Called as ``_crc8_calc(data, previous)`` it continues the CRC `previous` of
#: the bytes before `data`.
_crc8_calc = _fastcrc8.autosar

#: The published check value: CRC-8/AUTOSAR of b"123456789".
CRC8_AUTOSAR_CHECK = 0xDF


def crc8_autosar(data: bytes | bytearray | memoryview, crc: int | None = None) -> int:
    """CRC-8/AUTOSAR of `data`, in 0..255.

    `crc`, if given, is the CRC of the bytes that precede `data`, so
    ``crc8_autosar(b, crc8_autosar(a)) == crc8_autosar(a + b)``.
    """
    return _crc8_calc(data, crc)


def payload_crc(data: bytes | bytearray | memoryview, crc_byte: int, start: int) -> int:
    """The E2E CRC of a whole payload `data` whose CRC sits at index `crc_byte`
    (skipped), continuing from `start` (the message's `data_id_crc`)."""
    if crc_byte == 0:
        return _crc8_calc(data[1:], start)
    return _crc8_calc(data[crc_byte + 1:], _crc8_calc(data[:crc_byte], start))


def data_id_bytes(data_id: int) -> bytes:
    """The two Data ID bytes the CRC starts with: low byte, then high byte."""
    if isinstance(data_id, bool) or not isinstance(data_id, int) or not 0 <= data_id <= 0xFFFF:
        raise ValueError(f"E2E Data ID = {data_id!r}: must be an integer in 0..65535")
    return bytes((data_id & 0xFF, data_id >> 8))


def data_id_crc(data_id: int) -> int:
    """CRC-8/AUTOSAR of the two Data ID bytes alone: where `e2e_crc` continues from."""
    return _crc8_calc(data_id_bytes(data_id))


def e2e_crc(data_id: int, payload_without_crc: bytes | bytearray | memoryview) -> int:
    """The E2E CRC of one frame (SPEC §8.2), in 0..255.

    Parameters
    ----------
    data_id : int
        The message's 16-bit `E2E_DataID` (DBC attribute), 0..65535.
    payload_without_crc : bytes
        Every payload byte except the CRC byte, in order.

    The CRC runs over the Data ID low byte, the high byte, then the payload, so a
    frame copied onto a message with another Data ID fails its check.
    """
    return _crc8_calc(payload_without_crc, data_id_crc(data_id))
