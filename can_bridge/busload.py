"""Worst-case bus load of the DBC's frame set, with bit stuffing (SPEC §8.3).

Frame length on the wire, worst case (Davis, Burns, Bril, Lukkien 2007,
"Controller Area Network (CAN) schedulability analysis: refuted, revisited
and revised", eq. 3, including the 3-bit interframe space), n data bytes:

    standard 11-bit ID:  47 + 8 n + floor((34 + 8 n - 1) / 4)  bits
    extended 29-bit ID:  67 + 8 n + floor((54 + 8 n - 1) / 4)  bits
"""
from __future__ import annotations

from os import PathLike

import cantools

from can_bridge.errors import DbcError
from can_bridge.paths import DBC_PATH


def frame_bits_worst_case(n_bytes: int, *, extended: bool = False) -> int:
    """Worst-case length of one classical CAN data frame of `n_bytes` (0..8) [bit],
    stuff bits and the 3-bit interframe space included."""
    if isinstance(n_bytes, bool) or not isinstance(n_bytes, int) or not 0 <= n_bytes <= 8:
        raise ValueError(f"n_bytes = {n_bytes!r}: must be an integer in 0..8")
    if extended:
        return 67 + 8 * n_bytes + (54 + 8 * n_bytes - 1) // 4
    return 47 + 8 * n_bytes + (34 + 8 * n_bytes - 1) // 4


def _cycle_time_ms(message) -> int:
    """GenMsgCycleTime of `message` [ms] as written in the DBC (0 = event message)."""
    attribute = message.dbc.attributes.get("GenMsgCycleTime") if message.dbc else None
    if attribute is not None:
        return int(attribute.value)
    return int(message.cycle_time or 0)


def bus_load(dbc_path: str | PathLike = DBC_PATH, bitrate: int = 500_000) -> dict:
    """Worst-case load of every periodic message of the DBC at `bitrate` [bit/s].

    Each message is sent at the rate of its `GenMsgCycleTime` [ms] with its DBC
    length.  Event messages (cycle time 0) have no rate of their own: they are
    listed under ``"event_messages"`` with their frame length, and are *not* in
    the periodic total (SPEC §8: TCU_TrialCtrl goes out between trials).

    Returns
    -------
    dict
        ``"bitrate"`` [bit/s]; ``"messages"``: name -> {``"frame_id"``, ``"dlc"``
        [byte], ``"frame_bits"`` [bit, worst case], ``"cycle_time_ms"``,
        ``"bits_per_s"`` (None for an event message), ``"load_pct"``};
        ``"event_messages"``: names with cycle time 0; ``"periodic_bits_per_s"``;
        ``"bus_load_pct"``: the periodic total in % of `bitrate`.
    """
    if isinstance(bitrate, bool) or not isinstance(bitrate, int) or bitrate <= 0:
        raise ValueError(f"bitrate = {bitrate!r}: must be a positive integer [bit/s]")
    try:
        db = cantools.database.load_file(str(dbc_path), strict=True)
    except Exception as exc:  # cantools raises several unrelated types
        raise DbcError(f"cannot load DBC {dbc_path}: {exc}") from exc
    messages: dict[str, dict] = {}
    events: list[str] = []
    total = 0.0
    for message in sorted(db.messages, key=lambda m: m.frame_id):
        bits = frame_bits_worst_case(message.length, extended=message.is_extended_frame)
        cycle = _cycle_time_ms(message)
        if cycle > 0:
            rate = bits * 1000.0 / cycle
            total += rate
        else:
            rate = None
            events.append(message.name)
        messages[message.name] = {
            "frame_id": message.frame_id,
            "dlc": message.length,
            "frame_bits": bits,
            "cycle_time_ms": cycle,
            "bits_per_s": rate,
            "load_pct": None if rate is None else 100.0 * rate / bitrate,
        }
    return {
        "bitrate": bitrate,
        "messages": messages,
        "event_messages": events,
        "periodic_bits_per_s": total,
        "bus_load_pct": 100.0 * total / bitrate,
    }
