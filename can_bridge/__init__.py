"""The bus side of clutch-ilc: frames of `dbc/clutch.dbc` (SPEC §8), carried by python-can.

`Codec` is the one place that packs and unpacks bytes: physical values in,
`can.Message` out, and back, with the E2E protection of SPEC §8.2;
`can_bridge.messages` names the messages and value tables; the supervision
(`MessageSupervisor`, one per received stream) judges each frame's counter
and checks.  Nothing here opens a bus: a node takes any `can.BusABC`.
"""
from can_bridge.busload import bus_load, frame_bits_worst_case
from can_bridge.codec import Codec
from can_bridge.e2e import CRC8_AUTOSAR_CHECK, crc8_autosar, e2e_crc
from can_bridge.errors import CanBridgeError, DbcError, EncodeError
from can_bridge.messages import EcuFault, EcuState, Message, TrialRequest
from can_bridge.parser import STATUSES, Decoded, FrameStatus
from can_bridge.paths import DBC_PATH
from can_bridge.supervision import (AliveCounter, LinkState, MessageSupervisor, Refusal,
                                    SupervisionSettings)

__all__ = [
    "CRC8_AUTOSAR_CHECK",
    "DBC_PATH",
    "STATUSES",
    "AliveCounter",
    "CanBridgeError",
    "Codec",
    "DbcError",
    "Decoded",
    "EcuFault",
    "EcuState",
    "EncodeError",
    "FrameStatus",
    "LinkState",
    "Message",
    "MessageSupervisor",
    "Refusal",
    "SupervisionSettings",
    "TrialRequest",
    "bus_load",
    "crc8_autosar",
    "e2e_crc",
    "frame_bits_worst_case",
]
