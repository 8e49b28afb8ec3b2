"""A node written from dbc/clutch.dbc and SPEC §8 alone: what somebody else's
TCU or ECU would be.

It uses cantools, python-can and the DBC, and a bitwise CRC-8/AUTOSAR written
here from SPEC §8.2; nothing of can_bridge, so a test that pairs it with our
nodes checks the protocol, not our code against itself.  The E2E layout is read
off the DBC: a message is protected when it has a `*_CRC` signal (its byte is
the CRC over the little-endian `E2E_DataID` attribute and the other bytes), and
its `*_Counter` signal counts 0..15.  Used by the outside-node tests on the
virtual bus (tests/system/test_outside_node.py), on vcan0 (tests/socketcan) and
as the codec's independent CRC (tests/can_bridge/test_codec.py).
"""
from __future__ import annotations

import time
from pathlib import Path

import can
import cantools

DBC = Path(__file__).resolve().parents[1] / "dbc" / "clutch.dbc"


def crc8_autosar(data: bytes) -> int:
    """CRC-8/AUTOSAR the long way: poly 0x2F, init 0xFF, MSB first, final XOR 0xFF."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x2F) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def _signal(msg, suffix: str):
    return next((s for s in msg.signals if s.name.endswith(suffix)), None)


class OutsideNode:
    """Sends and receives the DBC's frames with the E2E of SPEC §8.2.

    `send`/`frame` put the next alive counter and the CRC into a protected
    message (`bad_crc=True` spoils the CRC byte) and wrap a `*_Tick` signal to
    its width; `recv` checks the CRC and the counter of what arrives and
    records every violation in `errors`; `wait_for` waits for a frame whose
    decoded signals match."""

    def __init__(self, bus: can.BusABC):
        self.bus = bus
        self.db = cantools.database.load_file(str(DBC), strict=True)
        self.tx_counter: dict[str, int] = {}
        self.rx_counter: dict[str, int] = {}
        self.errors: list[str] = []

    def tick_modulus(self, name: str) -> int:
        return 1 << _signal(self.db.get_message_by_name(name), "_Tick").length

    def _crc(self, msg, data: bytes) -> tuple[int, int]:
        """(index of the CRC byte, the CRC the payload should carry)."""
        sig = _signal(msg, "_CRC")
        assert sig.length == 8 and sig.start % 8 == 0 and sig.byte_order == "little_endian"
        i = sig.start // 8
        did = int(msg.dbc.attributes["E2E_DataID"].value)
        return i, crc8_autosar(bytes([did & 0xFF, did >> 8]) + bytes(data[:i]) + bytes(data[i + 1:]))

    def frame(self, name: str, *, bad_crc: bool = False, **signals) -> can.Message:
        msg = self.db.get_message_by_name(name)
        tick = _signal(msg, "_Tick")
        if tick is not None and tick.name in signals:
            signals[tick.name] %= 1 << tick.length
        if _signal(msg, "_CRC") is None:
            data = bytearray(msg.encode(signals))
        else:
            c = self.tx_counter.get(name, -1) + 1 & 0xF
            self.tx_counter[name] = c
            signals[_signal(msg, "_Counter").name] = c
            signals[_signal(msg, "_CRC").name] = 0
            data = bytearray(msg.encode(signals))
            i, crc = self._crc(msg, data)
            data[i] = crc ^ (0x5A if bad_crc else 0)
        return can.Message(arbitration_id=msg.frame_id, data=bytes(data), is_extended_id=False)

    def send(self, name: str, **kw) -> None:
        self.bus.send(self.frame(name, **kw))

    def recv(self, timeout: float = 2.0):
        """(message name, decoded signals) of the next DBC frame, or (None, None)."""
        raw = self.bus.recv(timeout)
        if raw is None or raw.is_error_frame or raw.is_remote_frame:
            return None, None
        try:
            msg = self.db.get_message_by_frame_id(raw.arbitration_id)
        except KeyError:
            return None, None
        data = bytes(raw.data)
        values = msg.decode(data)
        if _signal(msg, "_CRC") is not None:
            i, crc = self._crc(msg, data)
            if data[i] != crc:
                self.errors.append(f"{msg.name}: bad CRC")
            counter = values[_signal(msg, "_Counter").name]
            last = self.rx_counter.get(msg.name)
            if last is not None and counter != (last + 1) % 16:
                self.errors.append(f"{msg.name}: counter {last} -> {counter}")
            self.rx_counter[msg.name] = counter
        return msg.name, values

    def wait_for(self, name: str, timeout_s: float = 10.0, **want):
        """The next `name` frame whose decoded signals include `want` (compared as
        text, so a choice matches by its name), or None after `timeout_s`."""
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            got, values = self.recv(left)
            if got == name and all(str(values[k]) == str(v) for k, v in want.items()):
                return values
        return None
