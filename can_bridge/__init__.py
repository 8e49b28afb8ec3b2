"""The bus side of clutch-ilc: frames of `dbc/clutch.dbc` (SPEC §8), carried by python-can.

`Codec` is the one place that packs and unpacks bytes: physical values in,
`can.Message` out, and back, with the E2E protection of SPEC §8.2.  Nothing
here opens a bus: a node takes any `can.BusABC`.
"""
from can_bridge.busload import bus_load, frame_bits_worst_case
from can_bridge.codec import STATUSES, Codec, Decoded, benchmark
from can_bridge.e2e import CRC8_AUTOSAR_CHECK, crc8_autosar, e2e_crc
from can_bridge.errors import CanBridgeError, DbcError, EncodeError
from can_bridge.paths import DBC_PATH

__all__ = [
    "CRC8_AUTOSAR_CHECK",
    "DBC_PATH",
    "STATUSES",
    "CanBridgeError",
    "Codec",
    "DbcError",
    "Decoded",
    "EncodeError",
    "benchmark",
    "bus_load",
    "crc8_autosar",
    "e2e_crc",
    "frame_bits_worst_case",
]
