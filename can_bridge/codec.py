"""Frames of `dbc/clutch.dbc`: physical values in, `can.Message` out, and back.

The one module that knows the frame layout (STYLE 3).  cantools parses the DBC
once; from its model the codec precomputes, per message, the bit positions,
scalings and raw limits of every signal, so encoding and decoding one frame
is a handful of integer operations (a few microseconds), which lockstep at
10,000 ticks/s needs.  E2E protection and checking follow SPEC §8.2.

Conventions every node relies on:

* A message is E2E protected when the DBC gives it an `E2E_DataID` attribute
  of its own (a default does not count); it then has exactly one
  ``*_Counter`` signal (4 bit) and one ``*_CRC`` signal (8 bit, on a byte
  boundary), which the codec fills on encode and checks on decode.
* A ``*_Tick`` signal of L bits takes the full tick k >= 0 on encode and is
  sent as k mod 2^L; decode returns the raw k mod 2^L.
* An enumerated signal (one with a ``VAL_`` table) takes its value name or its
  integer on encode; decode returns the name, or the integer when the table
  has no name for it.
* Signals with factor 1 and offset 0 decode to `int`, all others to `float`.
"""
from __future__ import annotations

import math
import numbers
import time
from collections.abc import Mapping
from os import PathLike

import can
import cantools

from can_bridge.e2e import _crc8_calc as _crc8
from can_bridge.e2e import data_id_crc
from can_bridge.errors import DbcError, EncodeError
from can_bridge.paths import DBC_PATH

#: Every `Decoded.status`, in the order the checks run (the first failure wins).
STATUSES = (
    "ok",
    "error_frame",   # the frame is a CAN error frame
    "extended_id",   # a 29-bit ID: the bus carries standard IDs only
    "unknown_id",    # a standard ID the DBC does not define
    "remote",        # a remote (RTR) frame for one of our IDs
    "undecodable",   # a CAN FD frame, or a frame python-can could not describe
    "bad_dlc",       # DLC or data length differs from the DBC length
    "bad_crc",       # the E2E CRC does not match: nothing of the frame is trusted
    "counter",       # E2E counter not +1 on the last accepted frame (signals decoded)
    "out_of_range",  # a signal's raw value lies outside its DBC min..max (signals decoded)
)


class Decoded:
    """Result of `Codec.decode`: what a frame says and whether it can be trusted.

    Attributes
    ----------
    name : str | None
        DBC message name, None when the ID is not ours (or not a data frame
        we know).
    signals : dict[str, float | int | str]
        Physical values by signal name (enumerations as their lower-case
        ``VAL_`` name, or the raw int when unnamed; ``*_Tick`` as the raw
        k mod 2^L; counter and CRC as raw ints).  Empty when the frame cannot
        be trusted (every status except "ok", "counter", "out_of_range").
    status : str
        One of `STATUSES`.
    counter : int | None
        The E2E counter received (protected messages whose CRC matched), else None.
    counter_step : int | None
        (counter - counter of the last accepted frame of this message) mod 16:
        1 in sequence, 0 a repeat, 2..15 a jump (step - 1 frames lost).  None
        on the first accepted frame of the message and whenever `counter` is None.
    out_of_range : tuple[str, ...]
        Names of signals whose raw value lies outside the DBC min..max.
    """

    __slots__ = ("_name", "_signals", "_status", "_counter", "_counter_step", "_out_of_range")

    def __init__(self, name: str | None, signals: dict, status: str,
                 counter: int | None = None, counter_step: int | None = None,
                 out_of_range: tuple = ()):
        self._name = name
        self._signals = signals
        self._status = status
        self._counter = counter
        self._counter_step = counter_step
        self._out_of_range = out_of_range

    name = property(lambda self: self._name, doc="DBC message name, or None.")
    signals = property(lambda self: self._signals, doc="Physical values by signal name.")
    status = property(lambda self: self._status, doc="One of `STATUSES`.")
    counter = property(lambda self: self._counter, doc="Received E2E counter, or None.")
    counter_step = property(lambda self: self._counter_step,
                            doc="(counter - last accepted counter) mod 16, or None.")
    out_of_range = property(lambda self: self._out_of_range,
                            doc="Signals outside their DBC range.")

    @property
    def ok(self) -> bool:
        """True when the frame is one of ours, intact, in sequence and in range."""
        return self._status == "ok"

    def _key(self):
        return (self._name, self._signals, self._status, self._counter,
                self._counter_step, self._out_of_range)

    def __eq__(self, other):
        if not isinstance(other, Decoded):
            return NotImplemented
        return self._key() == other._key()

    __hash__ = None  # signals is a dict

    def __repr__(self) -> str:
        return (f"Decoded(name={self._name!r}, signals={self._signals!r}, status={self._status!r}, "
                f"counter={self._counter!r}, counter_step={self._counter_step!r}, "
                f"out_of_range={self._out_of_range!r})")


class _Signal:
    """Precomputed layout and scaling of one little-endian signal."""

    __slots__ = ("name", "message", "start", "length", "mask", "signed", "sign_bit",
                 "scale", "offset", "integer", "raw_min", "raw_max", "minimum", "maximum",
                 "tolerance", "low", "high", "unit", "choices", "names", "is_tick", "scaled",
                 "range_text", "decode_row")

    def __init__(self, message_name: str, signal):
        self.name = signal.name
        self.message = message_name
        self.start = signal.start
        self.length = signal.length
        self.mask = (1 << signal.length) - 1
        self.signed = bool(signal.is_signed)
        self.sign_bit = 1 << (signal.length - 1)
        self.scale = signal.scale
        self.offset = signal.offset
        self.integer = (signal.scale == 1 and signal.offset == 0
                        and float(signal.scale).is_integer())
        if self.integer:
            self.scale, self.offset = 1, 0
        lo_repr = -self.sign_bit if self.signed else 0
        hi_repr = (self.sign_bit - 1) if self.signed else self.mask
        scale, offset = float(signal.scale), float(signal.offset)
        raw_lo = lo_repr if signal.minimum is None else \
            math.ceil((signal.minimum - offset) / scale - 1e-6)
        raw_hi = hi_repr if signal.maximum is None else \
            math.floor((signal.maximum - offset) / scale + 1e-6)
        self.raw_min = max(lo_repr, raw_lo)
        self.raw_max = min(hi_repr, raw_hi)
        if self.raw_min > self.raw_max:
            raise DbcError(f"{message_name}.{signal.name}: DBC range "
                           f"[{signal.minimum}|{signal.maximum}] holds no raw value")
        self.minimum = self.raw_min * scale + offset
        self.maximum = self.raw_max * scale + offset
        # a physical value this close beyond a limit is the limit (float noise,
        # e.g. 4095 * 5e-7 vs 0.0020475): a millionth of one raw step
        self.tolerance = 1e-6 * abs(scale)
        self.low = self.minimum - self.tolerance
        self.high = self.maximum + self.tolerance
        self.unit = signal.unit or ""
        self.choices: dict[str, int] = {}
        self.names: dict[int, str] = {}
        if signal.choices:
            for raw, label in signal.choices.items():
                self.names[int(raw)] = str(label)
                self.choices[str(label)] = int(raw)
        self.is_tick = self.name.endswith("_Tick")
        self.scaled = not (self.is_tick or self.integer)
        if self.is_tick and (self.signed or not self.integer or self.raw_min != 0):
            raise DbcError(f"{message_name}.{signal.name}: a *_Tick signal must be unsigned, "
                           "factor 1, offset 0, minimum 0")
        # what decode needs, as one tuple: unpacked in its loop without attribute look-ups
        self.decode_row = (self.name, self.start, self.mask, self.sign_bit if self.signed else 0,
                           self.mask + 1, self.raw_min, self.raw_max, self.names or None,
                           self.integer, self.scale, self.offset)
        unit = f" {self.unit}" if self.unit else ""
        if self.integer:
            self.range_text = f"{self.raw_min}..{self.raw_max}{unit}"
        else:
            self.range_text = f"{self.minimum:.10g}..{self.maximum:.10g}{unit}"

    # ---- encode side ----
    def _fail(self, value, allowed: str) -> EncodeError:
        return EncodeError(f"{self.message}.{self.name} = {value!r}: {allowed}")

    def to_raw(self, value) -> int:
        """Raw (unsigned, masked) bits of the physical `value`; raises EncodeError."""
        # the two cases a node sends every tick first: a float on a scaled
        # signal, an int on a tick or plain integer signal
        kind = type(value)
        if kind is float and self.scaled:
            if self.low <= value <= self.high:
                raw = math.floor((value - self.offset) / self.scale + 0.5)
                if raw < self.raw_min:
                    raw = self.raw_min
                elif raw > self.raw_max:
                    raw = self.raw_max
                return raw & self.mask
        elif kind is int and (self.is_tick or self.integer) and self.raw_min <= value and \
                (self.is_tick or value <= self.raw_max):
            return value & self.mask
        return self._to_raw_checked(value)

    def _to_raw_checked(self, value) -> int:
        """`to_raw` for every other type and value: converts, or names the problem."""
        if self.choices and type(value) is str:
            raw = self.choices.get(value)
            if raw is None:
                raise self._fail(value, "must be one of "
                                 + ", ".join(f"{n!r} ({r})" for n, r in self.choices.items())
                                 + f" or an integer in {self.range_text}")
            return raw
        kind = type(value)
        if kind is not int and kind is not float:
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise self._fail(value, f"must be a number in {self.range_text}")
            value = int(value) if isinstance(value, numbers.Integral) else float(value)
            kind = type(value)
        if self.is_tick:
            if kind is float:
                if not value.is_integer():
                    raise self._fail(value, "must be a whole tick k >= 0 (sent as k mod "
                                     f"{self.mask + 1})")
                value = int(value)
            if value < 0:
                raise self._fail(value, f"must be a tick k >= 0 (sent as k mod {self.mask + 1})")
            return value & self.mask
        if self.integer and kind is int:
            raw = value
            if raw < self.raw_min or raw > self.raw_max:
                raise self._fail(value, f"outside {self.range_text}")
        else:
            if not (self.low <= value <= self.high):
                # also catches NaN, which fails every comparison
                raise self._fail(value, f"outside {self.range_text}")
            raw = math.floor((value - self.offset) / self.scale + 0.5)
            if raw < self.raw_min:
                raw = self.raw_min
            elif raw > self.raw_max:
                raw = self.raw_max
        return raw & self.mask


class _Message:
    """Precomputed layout of one DBC message and its E2E settings."""

    __slots__ = ("name", "frame_id", "length", "signals", "value_signals", "by_name", "decode_table",
                 "data_id", "crc_signal", "counter_signal", "crc_byte", "crc_start",
                 "tick_modulus", "cycle_time_ms", "senders")

    def __init__(self, message):
        self.name = message.name
        self.frame_id = message.frame_id
        self.length = message.length
        self.senders = tuple(message.senders or ())
        if message.is_extended_frame:
            raise DbcError(f"{self.name}: extended IDs are not used on this bus")
        if getattr(message, "is_fd", False):
            raise DbcError(f"{self.name}: CAN FD frames are not used on this bus")
        if not 0 <= self.length <= 8:
            raise DbcError(f"{self.name}: {self.length} bytes, but a classical CAN frame "
                           "carries at most 8")
        if message.is_multiplexed():
            raise DbcError(f"{self.name}: multiplexed messages are not supported")
        for signal in message.signals:
            if signal.byte_order != "little_endian" or signal.is_float:
                raise DbcError(f"{self.name}.{signal.name}: only little-endian integer "
                               "signals are supported")
        self.signals = tuple(_Signal(self.name, s) for s in message.signals)
        self.by_name = {s.name: s for s in self.signals}
        self.decode_table = tuple(s.decode_row for s in self.signals)
        attributes = message.dbc.attributes if message.dbc is not None else {}
        cycle = attributes.get("GenMsgCycleTime")
        self.cycle_time_ms = int(cycle.value) if cycle is not None else int(message.cycle_time or 0)
        ticks = [s for s in self.signals if s.is_tick]
        if len(ticks) > 1:
            raise DbcError(f"{self.name}: more than one *_Tick signal")
        self.tick_modulus = ticks[0].mask + 1 if ticks else None

        counters = [s for s in self.signals if s.name.endswith("_Counter")]
        crcs = [s for s in self.signals if s.name.endswith("_CRC")]
        data_id = attributes.get("E2E_DataID")
        if data_id is None:
            if counters or crcs:
                raise DbcError(f"{self.name}: has a counter or CRC signal but no E2E_DataID "
                               "attribute of its own")
            self.data_id = None
            self.crc_signal = self.counter_signal = None
            self.crc_byte = self.crc_start = None
            self.value_signals = self.signals
            return
        if len(counters) != 1 or len(crcs) != 1:
            raise DbcError(f"{self.name}: an E2E protected message needs exactly one "
                           "*_Counter and one *_CRC signal")
        counter, crc = counters[0], crcs[0]
        if counter.length != 4 or counter.signed or not counter.integer:
            raise DbcError(f"{self.name}.{counter.name}: must be 4 bit unsigned, factor 1, offset 0")
        if crc.length != 8 or crc.start % 8 or crc.signed or not crc.integer:
            raise DbcError(f"{self.name}.{crc.name}: must be 8 bit unsigned, factor 1, offset 0, "
                           "on a byte boundary")
        self.data_id = int(data_id.value)
        if not 0 <= self.data_id <= 0xFFFF:
            raise DbcError(f"{self.name}: E2E_DataID {self.data_id} outside 0..65535")
        self.crc_signal, self.counter_signal = crc, counter
        self.crc_byte = crc.start // 8
        self.crc_start = data_id_crc(self.data_id)
        self.value_signals = tuple(s for s in self.signals if s is not crc and s is not counter)

    def crc_of(self, data) -> int:
        """E2E CRC of the payload `data` (the CRC byte itself is skipped)."""
        i = self.crc_byte
        if i == 0:
            return _crc8(data[1:], self.crc_start)
        return _crc8(data[i + 1:], _crc8(data[:i], self.crc_start))


class Codec:
    """Encode and decode the frames of one DBC; one instance per node.

    The instance holds the node's transmit counter of each E2E-protected
    message (first frame 0, +1 per `encode`, 15 wraps to 0) and, per message
    it receives, the counter of the last accepted frame.  Encoding and
    decoding share no state, so a node may encode in one thread and decode in
    another; two threads must not encode (or decode) at the same time.

    Parameters
    ----------
    dbc_path : path
        The DBC (default: `DBC_PATH`, the project's `dbc/clutch.dbc`).
    """

    def __init__(self, dbc_path: str | PathLike = DBC_PATH):
        self.dbc_path = dbc_path
        try:
            self.database = cantools.database.load_file(str(dbc_path), strict=True)
        except Exception as exc:  # cantools raises several unrelated types
            raise DbcError(f"cannot load DBC {dbc_path}: {exc}") from exc
        plans = [_Message(m) for m in self.database.messages]
        self._by_name: dict[str, _Message] = {p.name: p for p in plans}
        self._by_id: dict[int, _Message] = {p.frame_id: p for p in plans}
        self._tx_counter: dict[str, int] = {p.name: 0 for p in plans if p.data_id is not None}
        self._rx_counter: dict[int, int] = {}

    # ---- the matrix ----
    @property
    def message_names(self) -> tuple[str, ...]:
        """Every message name of the DBC, by ascending frame ID."""
        return tuple(p.name for p in sorted(self._by_name.values(), key=lambda p: p.frame_id))

    def _plan(self, name: str) -> _Message:
        plan = self._by_name.get(name)
        if plan is None:
            raise EncodeError(f"unknown message {name!r}: the DBC has "
                              + ", ".join(self.message_names))
        return plan

    def frame_id(self, name: str) -> int:
        """Standard 11-bit arbitration ID of message `name`."""
        return self._plan(name).frame_id

    def message_name(self, frame_id: int) -> str | None:
        """Name of the message with arbitration ID `frame_id`, None if not in the DBC."""
        plan = self._by_id.get(frame_id)
        return plan.name if plan is not None else None

    def signal_names(self, name: str) -> tuple[str, ...]:
        """Signal names of message `name`, in DBC order."""
        return tuple(s.name for s in self._plan(name).signals)

    def length(self, name: str) -> int:
        """Payload length (DLC) of message `name` [byte]."""
        return self._plan(name).length

    def cycle_time_ms(self, name: str) -> int:
        """GenMsgCycleTime of message `name` [ms]; 0 for an event message."""
        return self._plan(name).cycle_time_ms

    def data_id(self, name: str) -> int | None:
        """E2E Data ID of message `name`, None if it is not protected."""
        return self._plan(name).data_id

    def is_protected(self, name: str) -> bool:
        """Whether message `name` carries an E2E counter and CRC."""
        return self._plan(name).data_id is not None

    def tick_modulus(self, name: str) -> int:
        """2^L of the message's L-bit ``*_Tick`` signal (its ticks are sent mod this)."""
        plan = self._plan(name)
        if plan.tick_modulus is None:
            raise EncodeError(f"{name}: has no *_Tick signal")
        return plan.tick_modulus

    def signal_range(self, message: str, signal: str) -> tuple[float, float]:
        """(minimum, maximum) physical value `encode` accepts for a signal
        (a ``*_Tick`` accepts any k >= 0)."""
        s = self._plan(message).by_name.get(signal)
        if s is None:
            raise EncodeError(f"{message}: unknown signal {signal!r}")
        return (s.minimum, s.maximum)

    # ---- counters ----
    def next_counter(self, name: str) -> int:
        """The counter the next `encode(name, ...)` will send."""
        plan = self._plan(name)
        if plan.data_id is None:
            raise EncodeError(f"{name}: is not E2E protected, it has no counter")
        return self._tx_counter[name]

    def reset_rx(self, name: str | None = None) -> None:
        """Forget the last accepted counter of message `name` (all messages if None),
        so its next frame is accepted with any counter, as a first frame is."""
        if name is None:
            self._rx_counter.clear()
        else:
            self._rx_counter.pop(self._plan(name).frame_id, None)

    # ---- encode ----
    def encode(self, name: str, signals: Mapping[str, float | int | str]) -> can.Message:
        """The frame of message `name` carrying the physical `signals`.

        Every signal of the message must be given, except the E2E counter and
        CRC of a protected message, which the codec fills: the counter is this
        codec's transmit counter of `name` (0 on the first frame, +1 per
        encode, 15 wraps to 0), the CRC is SPEC §8.2's.  For fault injection
        either may be given: an explicit ``*_Counter`` is sent as given and the
        sequence continues from it (the next frame sends it + 1); an explicit
        ``*_CRC`` is sent as given instead of the computed one.

        Values are rounded to the nearest raw step (halves away from -inf:
        floor(x / factor + 0.5)); unused payload bits are 0.

        Raises
        ------
        EncodeError
            Unknown message or signal, missing signal, a value outside the
            DBC range or of the wrong type (one line naming message, signal,
            value and what is allowed).
        """
        plan = self._by_name.get(name)
        if plan is None:
            plan = self._plan(name)  # raises
        packed = 0
        used = 0
        for s in plan.value_signals:
            try:
                value = signals[s.name]
            except KeyError:
                raise EncodeError(f"{name}.{s.name}: missing (the message needs "
                                  + ", ".join(x.name for x in plan.value_signals) + ")") from None
            packed |= s.to_raw(value) << s.start
            used += 1
        crc_given = None
        if plan.data_id is not None:
            counter_signal = plan.counter_signal
            given = signals.get(counter_signal.name)
            if given is None:
                counter = self._tx_counter[name]
            else:
                counter = counter_signal.to_raw(given)
                used += 1
            self._tx_counter[name] = (counter + 1) & 0xF
            packed |= counter << counter_signal.start
            crc_value = signals.get(plan.crc_signal.name)
            if crc_value is not None:
                crc_given = plan.crc_signal.to_raw(crc_value)
                used += 1
        if used != len(signals):
            self._reject_unknown(plan, signals)
        data = bytearray(packed.to_bytes(plan.length, "little"))
        if plan.data_id is not None:
            data[plan.crc_byte] = plan.crc_of(data) if crc_given is None else crc_given
        return can.Message(arbitration_id=plan.frame_id, data=data,
                           is_extended_id=False, dlc=plan.length)

    @staticmethod
    def _reject_unknown(plan: _Message, signals: Mapping) -> None:
        unknown = [k for k in signals if k not in plan.by_name]
        if unknown:
            raise EncodeError(f"{plan.name}: unknown signal {unknown[0]!r} (the message has "
                              + ", ".join(s.name for s in plan.signals) + ")")

    def encode_data(self, name: str, signals: Mapping[str, float | int | str]) -> bytes:
        """Payload bytes of `encode(name, signals)` (advances the counter likewise)."""
        return bytes(self.encode(name, signals).data)

    # ---- decode ----
    def decode(self, msg: can.Message) -> Decoded:
        """What frame `msg` says and whether it can be trusted; never raises.

        Checks in order (the first failure is the status): error frame,
        extended ID, unknown ID, remote frame, CAN FD, DLC/length, E2E CRC,
        E2E counter, DBC range.  A bad CRC leaves the counter state alone and
        gives no signals; a counter jump or repeat ("counter") and a raw value
        outside the DBC range ("out_of_range") still give the signals, and the
        expected counter resynchronises to the received one.  Unused payload
        bits are ignored (a later DBC may use them; the CRC covers them).
        """
        try:
            return self._decode(msg)
        except Exception:  # a frame python-can could build but nobody could describe
            return Decoded(None, {}, "undecodable")

    def _decode(self, msg: can.Message) -> Decoded:
        if msg.is_error_frame:
            return Decoded(None, {}, "error_frame")
        if msg.is_extended_id:
            return Decoded(None, {}, "extended_id")
        plan = self._by_id.get(msg.arbitration_id)
        if plan is None:
            return Decoded(None, {}, "unknown_id")
        name = plan.name
        if msg.is_remote_frame:
            return Decoded(name, {}, "remote")
        if msg.is_fd:
            return Decoded(name, {}, "undecodable")
        data = msg.data
        if msg.dlc != plan.length or len(data) != plan.length:
            return Decoded(name, {}, "bad_dlc")
        counter = step = None
        if plan.data_id is not None:
            if plan.crc_of(data) != data[plan.crc_byte]:
                return Decoded(name, {}, "bad_crc")
        packed = int.from_bytes(data, "little")
        values = {}
        bad = ()
        for name_s, start, mask, sign_bit, wrap, raw_min, raw_max, names, integer, scale, offset \
                in plan.decode_table:
            raw = packed >> start & mask
            if raw & sign_bit:
                raw -= wrap
            if raw < raw_min or raw > raw_max:
                bad += (name_s,)
            if names is not None:
                values[name_s] = names.get(raw, raw)
            elif integer:
                values[name_s] = raw
            else:
                values[name_s] = raw * scale + offset
        status = "ok"
        if plan.data_id is not None:
            counter = (packed >> plan.counter_signal.start) & 0xF
            last = self._rx_counter.get(plan.frame_id)
            self._rx_counter[plan.frame_id] = counter
            if last is not None:
                step = (counter - last) & 0xF
                if step != 1:
                    status = "counter"
        if bad and status == "ok":
            status = "out_of_range"
        return Decoded(name, values, status, counter, step, bad)


def benchmark(repeats: int = 20_000) -> dict[str, float]:
    """Cost of one encode and one decode per message [us], and of one command +
    measurement + bench-truth tick (encode and decode of each).

    Runs on a private codec; takes about ``repeats * 60 us``.  Numbers vary
    with the machine's load: take the minimum of a few calls.
    """
    codec_tx, codec_rx = Codec(), Codec()
    samples = {
        "TCU_ClutchCmd": {"ClutchCmd_Current": 612.3, "ClutchCmd_Tick": 123},
        "ECU_ClutchMeas": {"ClutchMeas_Torque": 151.25, "ClutchMeas_Tick": 123},
        "ECU_BenchTruth": {"Bench_TorqueTrue": 150.37, "Bench_PistonPos": 1.5e-3,
                           "Bench_Tick": 123},
        "ECU_Status": {"Status_State": "running", "Status_Trial": 7, "Status_Fault": "none",
                       "Status_DeadlineMisses": 0, "Status_RejectedCmds": 0},
    }
    result: dict[str, float] = {}
    clock = time.perf_counter
    for name, signals in samples.items():
        encode = codec_tx.encode
        t0 = clock()
        for _ in range(repeats):
            encode(name, signals)
        result[f"encode_us.{name}"] = (clock() - t0) / repeats * 1e6
        frames = [encode(name, signals) for _ in range(16)]
        decode = codec_rx.decode
        t0 = clock()
        for i in range(repeats):
            decode(frames[i & 15])
        result[f"decode_us.{name}"] = (clock() - t0) / repeats * 1e6
    result["tick_us"] = sum(result[f"{op}_us.{m}"] for op in ("encode", "decode")
                            for m in ("TCU_ClutchCmd", "ECU_ClutchMeas", "ECU_BenchTruth"))
    return result
