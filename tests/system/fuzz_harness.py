#!/usr/bin/env python3
"""Fuzz the bus: the codec's decoder and both nodes receive random
and mutated frames; no exception may escape and no invalid value may reach the
plant or the controller.

    .venv/bin/python scripts/fuzz_bus.py --frames 1000000 --seed 1            # every part
    .venv/bin/python scripts/fuzz_bus.py --frames 200000 --part ecu --seed 5

Prints the counts of each part (frames by kind, decode statuses, plant steps,
trials, observer values checked) and every violation; exits 1 on any escaped
exception or invalid value, 0 otherwise.  Deterministic for a seed on one
Python version (`random.Random` and test-owned clocks; the TCU part's ECU is
in-process, so only the virtual bus's thread-free queues carry its frames).
tests/test_fuzz.py runs the same parts with 100,000 frames each.

The parts:

* ``codec``: every frame goes to `Codec.decode`, which is checked against an
  independent oracle: the status each frame must get from its flags, ID,
  length and CRC (`can_bridge.e2e`, computed here), the counter step, and for
  every decodable frame the values cantools decodes from the same bytes.
  "undecodable" is allowed for CAN FD frames only (anything else would be a
  swallowed exception).
* ``ecu`` (lockstep and real time on a `ManualClock`): frames reach
  `EcuNode.handle` directly or through its bus and `service()`, mixed with
  valid trial control and commands for the tick the ECU expects next, so
  trials really run.  The plant is a spy: every `step(current)` must be
  finite, within the DBC's 0..1200 mA and a current some valid command
  carried (or 0, the open clutch); in lockstep it must be the current of the
  very frame being handled.  Every `reset(n, trial=i)` must happen while a
  frame is handled that decodes on its own (fresh counter state) as a valid
  `start` with N = n >= 1 and trial i (0 counts as 1).  Every frame the ECU
  sends must decode as ok.
* ``tcu`` (lockstep, a real ECU behind the in-process virtual bus): garbage
  frames are mixed into the TCU's receive path around every real ECU frame
  (random and mutated frames, bit-flipped copies of the real frame).  Garbage
  here is every frame a receiver must refuse from its type, ID, length or CRC
  alone: a frame that happens to pass the CRC check of ECU_ClutchMeas or
  ECU_Status (a random payload passes 1 time in 256: CRC-8's residual error
  rate, not a fault a node can detect) is not used as garbage.  The observer
  is a spy: every `step(u, y)` must be finite, y within the DBC torque range,
  u the commanded current and y exactly what the ECU sent for that tick.
"""
from __future__ import annotations

import argparse
import itertools
import json
import logging
import math
import random
import sys
import time
import traceback
from collections import Counter, deque
from dataclasses import dataclass, field

import can
import numpy as np

from can_bridge import STATUSES, Codec, Message
from can_bridge.supervision import AliveCounter
from can_bridge.clock import ManualClock
from can_bridge.e2e import e2e_crc
from can_bridge.virtual import FastVirtualBus

CMD, MEAS, BENCH, CTRL, STATUS = (Message.CLUTCH_CMD, Message.CLUTCH_MEAS, Message.BENCH_TRUTH,
                                  Message.TRIAL_CTRL, Message.STATUS)
FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)
#: kinds of frames and their weights
KINDS = {
    "valid": 20,            # a valid frame (in the node parts: what the node's peer would send)
    "bit_flip": 14,         # a valid frame with 1..3 payload bits flipped
    "forged_crc": 8,        # one of our IDs and lengths, random payload, CRC made to match
    "random_payload": 10,   # one of our IDs and lengths, random payload
    "our_id_any_dlc": 7,    # one of our IDs, DLC 0..8, random payload
    "random_id": 8,         # any standard ID, DLC 0..8
    "replay": 4,            # an earlier valid frame again (stale counter)
    "extended": 5,          # 29-bit IDs, ours among them
    "remote": 5,            # remote frames, our IDs among them
    "error": 3,             # error frames
    "fd": 5,                # CAN FD frames, our IDs and valid payloads among them
    "dlc_mismatch": 5,      # DLC field and data length disagree, DLC up to 15
    "wrong_data_id": 3,     # a valid payload of one message on another's ID
    "multi_bit": 3,         # a valid frame with 4..16 bits flipped
}
#: violations kept in full per part (all are counted)
_MAX_KEPT = 20
#: violation kinds of bugs reported and not yet fixed (tests/test_fuzz.py holds a strict
#: xfail reproducer of each; remove the kind here when that test passes)
KNOWN_BUGS: frozenset = frozenset()


@dataclass
class Violation:
    part: str
    kind: str
    detail: str
    frame: str = ""
    frame_status: str = ""  # how the frame being handled decodes on its own ("" if none)

    def line(self) -> str:
        return f"[{self.part}] {self.kind}: {self.detail}" + (f" | frame {self.frame}" if self.frame else "")


@dataclass
class Report:
    part: str
    frames: int = 0
    kinds: Counter = field(default_factory=Counter)
    statuses: Counter = field(default_factory=Counter)
    stats: Counter = field(default_factory=Counter)
    violations: list = field(default_factory=list)
    violation_counts: Counter = field(default_factory=Counter)
    seconds: float = 0.0

    def violate(self, kind: str, detail: str, frame=None, frame_status: str = "") -> None:
        self.violation_counts[kind] += 1
        if len(self.violations) < _MAX_KEPT:
            self.violations.append(Violation(self.part, kind, detail, _describe(frame) if frame is not None else "",
                                             frame_status))

    def as_dict(self) -> dict:
        return {"part": self.part, "frames": self.frames, "seconds": round(self.seconds, 2),
                "kinds": dict(self.kinds), "statuses": dict(self.statuses), "stats": dict(self.stats),
                "violations": dict(self.violation_counts)}


def _describe(msg) -> str:
    flags = "".join(c for c, on in (("X", msg.is_extended_id), ("R", msg.is_remote_frame),
                                    ("E", msg.is_error_frame), ("F", msg.is_fd)) if on)
    return f"id=0x{msg.arbitration_id:X}{'/' + flags if flags else ''} dlc={msg.dlc} data={bytes(msg.data).hex()}"


def _message(arbitration_id, data=b"", dlc=None, **flags) -> can.Message:
    data = bytearray(data)
    return can.Message(arbitration_id=arbitration_id, data=data, dlc=len(data) if dlc is None else dlc,
                       is_extended_id=flags.pop("is_extended_id", False), check=False, **flags)


# ---- the frames ------------------------------------------------------------
class Layout:
    """What the oracle knows of the DBC, read through cantools (not through the codec's tables)."""

    def __init__(self, codec: Codec):
        self.db = codec.database
        self.by_id = {}
        self.counter_start = {}
        for m in self.db.messages:
            crc = next((s for s in m.signals if s.name.endswith("_CRC")), None)
            counter = next((s for s in m.signals if s.name.endswith("_Counter")), None)
            data_id = codec.data_id(m.name)
            self.by_id[m.frame_id] = (m, data_id, crc.start // 8 if crc is not None else None)
            if counter is not None:
                self.counter_start[m.frame_id] = counter.start
        self.ids = sorted(self.by_id)
        self.id_of = {m.name: m.frame_id for m in self.db.messages}

    def crc_ok(self, frame_id: int, data) -> bool:
        m, data_id, byte = self.by_id[frame_id]
        if data_id is None:
            return True
        return e2e_crc(data_id, bytes(data[:byte]) + bytes(data[byte + 1:])) == data[byte]

    def with_crc(self, frame_id: int, data: bytearray) -> bytearray:
        m, data_id, byte = self.by_id[frame_id]
        if data_id is not None:
            data[byte] = e2e_crc(data_id, bytes(data[:byte]) + bytes(data[byte + 1:]))
        return data

    def intact(self, msg) -> str | None:
        """The message name if `msg` passes every check a receiver makes on the frame
        alone (type, ID, length, CRC; not the counter, not the ranges), else None."""
        if msg.is_error_frame or msg.is_extended_id or msg.is_remote_frame or msg.is_fd:
            return None
        entry = self.by_id.get(msg.arbitration_id)
        if entry is None or msg.dlc != entry[0].length or len(msg.data) != entry[0].length:
            return None
        return entry[0].name if self.crc_ok(msg.arbitration_id, msg.data) else None


class FrameFactory:
    """Random and mutated frames; `valid(name)` encodes in-range values of a message
    with its own codec (counters in sequence, as one sender's)."""

    def __init__(self, rng: random.Random, layout: Layout, weights: dict | None = None):
        self.rng, self.layout = rng, layout
        self.codec = Codec()
        self.pool: deque = deque(maxlen=64)   # recent valid frames
        weights = weights or KINDS
        self.kinds = list(weights)
        self.cum = list(itertools.accumulate(weights.values()))
        self.makers = {k: getattr(self, "_" + k) for k in self.kinds if k != "valid"}
        self._ranges: dict = {}
        self._names: dict = {}

    def kind(self) -> str:
        return self.rng.choices(self.kinds, cum_weights=self.cum)[0]

    def frame(self, kind: str, valid=None) -> can.Message:
        """A frame of `kind`; `valid` (a callable) makes the "valid" ones, else `valid_any`."""
        if kind == "valid":
            return valid() if valid is not None else self.valid_any()
        return self.makers[kind]()

    # values
    def _range(self, message: str, signal: str):
        key = (message, signal)
        got = self._ranges.get(key)
        if got is None:
            s = self.layout.db.get_message_by_name(message).get_signal_by_name(signal)
            got = self._ranges[key] = self.codec.signal_range(message, signal) + (s.scale == 1 and s.offset == 0,)
        return got

    def value(self, message: str, signal: str):
        if signal.endswith("_Tick"):
            return self.rng.randrange(0, 5000)
        lo, hi, integer = self._range(message, signal)
        r = self.rng.random()
        if r < 0.1:
            v = lo
        elif r < 0.2:
            v = hi
        else:
            v = self.rng.uniform(lo, hi)
        return int(round(v)) if integer else float(v)

    def signals(self, name: str) -> dict:
        names = self._names.get(name)
        if names is None:
            names = self._names[name] = [s for s in self.codec.signal_names(name)
                                         if not s.endswith(("_Counter", "_CRC"))]
        return {s: self.value(name, s) for s in names}

    def valid(self, name: str, signals: dict | None = None) -> can.Message:
        msg = self.codec.encode(name, self.signals(name) if signals is None else signals)
        self.pool.append(msg)
        return msg

    def valid_any(self) -> can.Message:
        return self.valid(self.layout.by_id[self.rng.choice(self.layout.ids)][0].name)

    def _base(self) -> can.Message:
        if self.pool and self.rng.random() < 0.7:
            return self.rng.choice(self.pool)
        return self.valid_any()

    def bad_value(self, msg) -> can.Message:
        """`msg` with one value signal set to a random raw value of its full width
        (so possibly outside its DBC range) and the CRC made to match again."""
        m = self.layout.by_id[msg.arbitration_id][0]
        s = self.rng.choice([s for s in m.signals if not s.name.endswith(("_Counter", "_CRC"))])
        mask = (1 << s.length) - 1
        packed = int.from_bytes(msg.data, "little") & ~(mask << s.start) | (self.rng.getrandbits(s.length) << s.start)
        data = bytearray(packed.to_bytes(len(msg.data), "little"))
        return _message(msg.arbitration_id, self.layout.with_crc(msg.arbitration_id, data))

    def flipped(self, msg, n_bits: int) -> can.Message:
        data = bytearray(msg.data)
        nbits = 8 * len(data)
        if nbits == 0:
            return _message(msg.arbitration_id ^ (1 << self.rng.randrange(11)))
        for bit in self.rng.sample(range(nbits), min(n_bits, nbits)):
            data[bit // 8] ^= 1 << (bit % 8)
        return _message(msg.arbitration_id, data)

    def _bytes(self, n: int) -> bytearray:
        return bytearray(self.rng.getrandbits(8 * n).to_bytes(n, "little")) if n else bytearray()

    # kinds
    def _bit_flip(self):
        return self.flipped(self._base(), self.rng.randint(1, 3))

    def _multi_bit(self):
        return self.flipped(self._base(), self.rng.randint(4, 16))

    def _forged_crc(self):
        fid = self.rng.choice(self.layout.ids)
        data = self._bytes(self.layout.by_id[fid][0].length)
        return _message(fid, self.layout.with_crc(fid, data))

    def _random_payload(self):
        fid = self.rng.choice(self.layout.ids)
        return _message(fid, self._bytes(self.layout.by_id[fid][0].length))

    def _our_id_any_dlc(self):
        return _message(self.rng.choice(self.layout.ids), self._bytes(self.rng.randint(0, 8)))

    def _random_id(self):
        return _message(self.rng.getrandbits(11), self._bytes(self.rng.randint(0, 8)))

    def _replay(self):
        base = self._base()
        return _message(base.arbitration_id, base.data)

    def _extended(self):
        fid = self.rng.choice(self.layout.ids) if self.rng.random() < 0.5 else self.rng.getrandbits(29)
        data = self._base().data if self.rng.random() < 0.5 else self._bytes(self.rng.randint(0, 8))
        return _message(fid, data, is_extended_id=True)

    def _remote(self):
        fid = self.rng.choice(self.layout.ids) if self.rng.random() < 0.7 else self.rng.getrandbits(11)
        return _message(fid, b"", dlc=self.rng.randint(0, 8), is_remote_frame=True)

    def _error(self):
        return _message(self.rng.getrandbits(11) if self.rng.random() < 0.5 else 0,
                        self._bytes(self.rng.randint(0, 8)), is_error_frame=True)

    def _fd(self):
        fid = self.rng.choice(self.layout.ids)
        if self.rng.random() < 0.5:
            base = self._base()
            fid, data = base.arbitration_id, base.data  # a valid payload, as an FD frame
        else:
            data = self._bytes(self.rng.choice(FD_LENGTHS))
        return _message(fid, data, is_fd=True, bitrate_switch=self.rng.random() < 0.5)

    def _dlc_mismatch(self):
        base = self._base()
        data = bytearray(base.data)
        r = self.rng.random()
        if r < 0.4:
            dlc = self.rng.choice([d for d in range(16) if d != len(data)])
        elif r < 0.7:
            data = data[:self.rng.randrange(len(data))] if data else self._bytes(3)
            dlc = base.dlc
        else:
            data += self._bytes(self.rng.randint(1, 4))
            dlc = base.dlc if self.rng.random() < 0.5 else len(data)
        return _message(base.arbitration_id, data, dlc=dlc)

    def _wrong_data_id(self):
        base = self._base()
        others = [i for i in self.layout.ids if i != base.arbitration_id
                  and self.layout.by_id[i][0].length == len(base.data)]
        return _message(self.rng.choice(others) if others else base.arbitration_id ^ 1, base.data)


# ---- the codec part --------------------------------------------------------
class CodecOracle:
    """What `Codec.decode` must say about each frame, and what the receiver's alive-counter
    state machine (`can_bridge.supervision.AliveCounter`, one per stream, fed the frames
    that pass every frame check) must say of its counter; tracks counters itself."""

    def __init__(self, layout: Layout):
        self.layout = layout
        self.last: dict[int, int] = {}
        self.alive: dict[int, AliveCounter] = {}
        self.ranges = {}
        for m, _, _ in layout.by_id.values():
            for s in m.signals:
                tol = 1e-6 * abs(s.scale)
                self.ranges[(m.name, s.name)] = (s.minimum - tol, s.maximum + tol)

    def check(self, msg, d, report: Report) -> None:
        expect = self.expected_status(msg)
        if d.status not in STATUSES:
            report.violate("unknown_status", repr(d.status), msg)
            return
        if expect is None:  # passes the frame checks: counter, values
            m, data_id, _ = self.layout.by_id[msg.arbitration_id]
            scaled = m.decode(bytes(msg.data), decode_choices=False, scaling=True)
            bad = tuple(s.name for s in m.signals
                        if not (self.ranges[(m.name, s.name)][0] <= scaled[s.name] <= self.ranges[(m.name, s.name)][1]))
            if data_id is not None:
                counter = (int.from_bytes(msg.data, "little") >> self.layout.counter_start[msg.arbitration_id]) & 0xF
                if d.counter != counter:
                    report.violate("counter", f"decoded counter {d.counter}, expected {counter}", msg)
                if not bad:  # the receiver's state machine sees what passes the frame checks
                    last = self.last.get(msg.arbitration_id)
                    self.last[msg.arbitration_id] = counter
                    step = None if last is None else (counter - last) & 0xF
                    alive = self.alive.setdefault(msg.arbitration_id, AliveCounter())
                    alive.check(d.counter)
                    if alive.step != step:
                        report.violate("counter", f"counter {d.counter}: step {alive.step}, expected {step}", msg)
            values = {s.name: (str(s.choices[scaled[s.name]]) if s.choices and scaled[s.name] in s.choices
                               else scaled[s.name]) for s in m.signals}
            status = "out_of_range" if bad else "ok"
            if d.status != status:
                report.violate("status", f"decoded {d.status}, expected {status}", msg)
            if d.out_of_range != bad:
                report.violate("out_of_range", f"decoded {d.out_of_range}, expected {bad}", msg)
            for name, v in values.items():
                got = d.signals.get(name)
                if not isinstance(v, str):
                    ok = got is not None and not isinstance(got, str) and math.isclose(got, v, rel_tol=1e-12,
                                                                                         abs_tol=1e-12)
                else:
                    ok = got == str(v)
                if not ok or (isinstance(got, float) and not math.isfinite(got)):
                    report.violate("value", f"{name}: decoded {got!r}, cantools {v!r}", msg)
            if set(d.signals) != set(values):
                report.violate("signals", f"decoded {sorted(d.signals)}, cantools {sorted(values)}", msg)
        elif d.status != expect:
            report.violate("status", f"decoded {d.status}, expected {expect}", msg)
        elif d.signals:
            report.violate("signals", f"a refused frame ({d.status}) gave signals", msg)

    def expected_status(self, msg) -> str | None:
        """The refusal status of `msg`, or None if it passes every frame check."""
        if msg.is_error_frame:
            return "error_frame"
        if msg.is_extended_id:
            return "extended_id"
        entry = self.layout.by_id.get(msg.arbitration_id)
        if entry is None:
            return "unknown_id"
        if msg.is_remote_frame:
            return "remote"
        if msg.is_fd:
            return "undecodable"
        if msg.dlc != entry[0].length or len(msg.data) != entry[0].length:
            return "bad_dlc"
        if not self.layout.crc_ok(msg.arbitration_id, msg.data):
            return "bad_crc"
        return None


def fuzz_codec(n_frames: int, seed: int) -> Report:
    """`Codec.decode` on `n_frames` frames of every kind, against `CodecOracle`."""
    report = Report("codec")
    t0 = time.perf_counter()
    codec = Codec()
    layout = Layout(codec)
    oracle = CodecOracle(layout)
    factory = FrameFactory(random.Random(seed), layout)
    for _ in range(n_frames):
        kind = factory.kind()
        msg = factory.frame(kind)
        report.kinds[kind] += 1
        try:
            d = codec.decode(msg)
        except Exception as exc:  # the contract: decode never raises
            report.violate("exception", f"decode raised {exc!r}", msg)
            continue
        report.statuses[d.status] += 1
        oracle.check(msg, d, report)
    report.frames = n_frames
    report.seconds = time.perf_counter() - t0
    return report


# ---- the ECU part ----------------------------------------------------------
class InboxBus(can.BusABC):
    """The ECU's bus in the fuzz: frames to receive are put in `inbox`; what the
    node sends is collected in `sent`; `handling` is the frame last received."""

    def __init__(self):
        self.inbox: deque = deque()
        self.sent: list = []
        self.handling = None
        self.channel_info = "fuzz inbox"
        super().__init__(channel=None)

    def send(self, msg, timeout=None) -> None:
        self.sent.append(msg)

    def _recv_internal(self, timeout):
        if self.inbox:
            self.handling = self.inbox.popleft()
            return self.handling, False
        return None, False


class SpyPlant:
    """The ECU's plant, with every `step` and `reset` checked by the harness first."""

    def __init__(self, plant, harness):
        self._plant, self._harness = plant, harness

    def __getattr__(self, name):
        return getattr(self._plant, name)

    def reset(self, n_ticks=None, *, trial=None):
        self._harness.on_reset(n_ticks, trial)
        return self._plant.reset(n_ticks, trial=trial)

    def step(self, current_ma):
        self._harness.on_step(current_ma)
        return self._plant.step(current_ma)


class EcuHarness:
    """One EcuNode on an InboxBus and a ManualClock, with a spy plant."""

    def __init__(self, seed: int, realtime: bool, report: Report, plant=None, node_factory=None):
        from clutch_ilc.config.loader import load_config
        from clutch_ilc.config.factory import make_plant
        from firmware_sim.ecu_node import EcuNode

        self.report, self.realtime = report, realtime
        self.rng = random.Random(seed)
        self.clock = ManualClock()
        self.bus = InboxBus()
        self.plant = SpyPlant(plant if plant is not None else make_plant(load_config(None)), self)
        self.node = (node_factory or EcuNode)(self.bus, self.plant, self.clock, realtime=realtime)
        self.oracle_codec = Codec()   # decodes one frame on its own (decoding keeps no state)
        self.layout = Layout(self.oracle_codec)
        self.factory = FrameFactory(self.rng, self.layout)
        self.tcu_codec = Codec()      # the ECU's peer: its frames are in sequence, whatever the factory sends
        self.cmd_max = self.oracle_codec.signal_range(CMD, "ClutchCmd_Current")[1]
        self.cmd_id = self.oracle_codec.frame_id(CMD)
        self.valid_currents = {0.0}
        self.intact_out_of_range = set()  # currents of E2E-intact commands outside the DBC range
        self.next_tick = 0            # the tick the ECU expects next, from its answers
        self.in_handle = False

    # what a frame says on its own
    def alone(self, msg):
        return self.oracle_codec.decode(msg)

    def on_reset(self, n_ticks, trial) -> None:
        self.report.stats["plant_resets"] += 1
        msg = self.bus.handling if self.in_handle else None
        if msg is None:
            self.report.violate("reset_outside_a_frame", f"reset({n_ticks}, trial={trial})")
            return
        d = self.alone(msg)
        s = d.signals
        if not (d.name == CTRL and d.ok and s["TrialCtrl_Request"] == "start" and s["TrialCtrl_Ticks"] >= 1
                and n_ticks == s["TrialCtrl_Ticks"] and trial == max(s["TrialCtrl_Trial"], 1)):
            self.report.violate("reset_not_a_valid_start", f"reset({n_ticks}, trial={trial}) on {d!r}", msg,
                                d.status)
        self.next_tick = 0

    def on_step(self, current) -> None:
        self.report.stats["plant_steps"] += 1
        msg = self.bus.handling
        d = self.alone(msg) if msg is not None else None
        status = d.status if d is not None else ""
        c = float(current) if isinstance(current, (int, float, np.floating)) else math.nan
        if not (math.isfinite(c) and 0.0 <= c <= self.cmd_max):
            # an E2E-intact command whose value is outside the DBC range, accepted because its
            # counter jumped (a codec that judged the counter before the range): a bug once in KNOWN_BUGS
            kind = "current_out_of_range" + ("_from_an_e2e_intact_frame" if c in self.intact_out_of_range else "")
            self.report.violate(kind, f"plant.step({current!r})", msg, status)
            return
        if c not in self.valid_currents:
            self.report.violate("current_never_commanded", f"plant.step({current!r})", msg, status)
        if not self.realtime:
            if not self.in_handle or d is None or d.name != CMD or d.signals.get("ClutchCmd_Current") != c:
                self.report.violate("lockstep_step_not_from_its_command", f"plant.step({current!r}) on {d!r}",
                                    msg, status)

    def valid_frame(self) -> can.Message:
        """What a TCU would send: mostly the command the ECU expects next, sometimes trial control."""
        r = self.rng.random()
        if r < 0.04:
            req = self.rng.choices(["start", "abort", "idle"], [0.7, 0.15, 0.15])[0]
            ticks = self.rng.randint(1, 200) if self.rng.random() < 0.9 else self.rng.choice(
                [0, self.rng.randint(201, 3000)])
            trial = self.rng.randint(0, 40) if self.rng.random() < 0.9 else self.rng.randint(0, 65535)
            return self._peer(CTRL, {"TrialCtrl_Request": req, "TrialCtrl_Trial": trial, "TrialCtrl_Ticks": ticks})
        r = self.rng.random()
        tick = self.next_tick if r < 0.8 else (max(self.next_tick - 1, 0) if r < 0.9
                                              else self.rng.randrange(0, 200))
        return self._peer(CMD, {"ClutchCmd_Current": self.factory.value(CMD, "ClutchCmd_Current"),
                                "ClutchCmd_Tick": tick})

    def _peer(self, name: str, signals: dict) -> can.Message:
        if self.rng.random() < 0.05:  # a frame lost on the way: the next one's counter jumps by 2
            self.tcu_codec.encode(name, signals)
            self.report.stats["peer_frames_lost"] += 1
        msg = self.tcu_codec.encode(name, signals)
        if self.rng.random() < 0.05:  # a sender's bug: any raw value in a signal, E2E intact
            msg = self.factory.bad_value(msg)
            self.report.stats["peer_bad_values"] += 1
        self.factory.pool.append(msg)  # bit flips and replays of what the TCU sent, too
        return msg

    def note_delivered(self, msg) -> None:
        if msg.arbitration_id == self.cmd_id:
            d = self.alone(msg)
            if d.name == CMD and d.ok:
                self.valid_currents.add(d.signals["ClutchCmd_Current"])
            elif d.name == CMD and d.status == "out_of_range":
                self.intact_out_of_range.add(d.signals["ClutchCmd_Current"])

    def read_sent(self) -> None:
        for msg in self.bus.sent:
            d = self.alone(msg)
            self.report.stats[f"ecu_sent.{d.name}"] += 1
            if not d.ok:
                self.report.violate("ecu_sent_a_bad_frame", repr(d), msg)
            elif d.name == MEAS:  # the answer of tick k: next comes k + 1 (a resent answer moves nothing)
                tick, mod = d.signals["ClutchMeas_Tick"], self.oracle_codec.tick_modulus(MEAS)
                if tick != (self.next_tick - 1) % mod:
                    self.next_tick += (tick - self.next_tick) % mod + 1
            elif d.name == STATUS:
                self.report.stats[f"ecu_state.{d.signals['Status_State']}"] += 1
        self.bus.sent.clear()

    def run(self, n_frames: int) -> None:
        rng = self.rng
        sent = 0
        self.node.poll()
        while sent < n_frames:
            if rng.random() < 0.3:  # a stretch of clean traffic, so trials run for a while
                for _ in range(rng.randint(1, 8)):
                    self.deliver([self._valid(self.valid_frame())])  # made when due: the tick is right
                    sent += 1
            else:
                batch = [self._next_frame() for _ in range(rng.randint(1, 4))]
                self.deliver(batch)
                sent += len(batch)
        self.report.frames += sent

    def deliver(self, batch: list) -> None:
        """Hand `batch` to the node (by `handle`, or through its bus and `service`),
        check what it sent, let time pass."""
        node, bus = self.node, self.bus
        try:
            if self.rng.random() < 0.5:
                for msg in batch:
                    bus.handling, self.in_handle = msg, True
                    node.handle(msg)
                    self.in_handle = False
                bus.handling = None
                node.poll()
            else:
                bus.inbox.extend(batch)
                self.in_handle = True  # service() handles each frame as it receives it
                node.service()
        except Exception as exc:
            self.report.violate("exception", f"{type(exc).__name__}: {exc} "
                                f"({traceback.extract_tb(exc.__traceback__)[-1].name})", bus.handling)
            bus.inbox.clear()
        finally:
            self.in_handle = False
            bus.handling = None
        self.read_sent()
        self.clock.advance(self.rng.random() * (0.6e-3 if self.realtime else 0.2e-3))

    def _next_frame(self):
        kind = self.factory.kind()
        msg = self.factory.frame(kind, valid=self.valid_frame)
        self.report.kinds[kind] += 1
        self.note_delivered(msg)
        return msg

    def _valid(self, msg):
        self.report.kinds["valid"] += 1
        self.note_delivered(msg)
        return msg


def fuzz_ecu(n_frames: int, seed: int, realtime: bool = False, node_factory=None) -> Report:
    """`n_frames` frames into an EcuNode (or what `node_factory(bus, plant, clock,
    realtime=...)` makes) on a ManualClock, with the checks of `EcuHarness`."""
    report = Report("ecu_realtime" if realtime else "ecu_lockstep")
    t0 = time.perf_counter()
    harness = EcuHarness(seed, realtime, report, node_factory=node_factory)
    try:
        harness.run(n_frames)
    finally:
        harness.bus.shutdown()
    report.seconds = time.perf_counter() - t0
    return report


# ---- the TCU part ----------------------------------------------------------
class MixingBus(can.BusABC):
    """The TCU's bus with garbage mixed into what it receives: before every real
    frame a random number of garbage frames (mean `per_frame`), and now and then
    one while the bus is silent."""

    def __init__(self, bus, make_garbage, rng: random.Random, per_frame: float):
        self._bus, self._garbage, self._rng, self.per_frame = bus, make_garbage, rng, per_frame
        self._queue: deque = deque()
        self.garbage_delivered = 0
        self.channel_info = f"{bus.channel_info} (fuzzed)"
        super().__init__(channel=None)

    def send(self, msg, timeout=None) -> None:
        self._bus.send(msg, timeout)

    def _recv_internal(self, timeout):
        if not self._queue:
            msg = self._bus.recv(timeout=0.0 if self._rng.random() < 0.3 else timeout)
            if msg is None:
                if self._rng.random() < 0.3:
                    self.garbage_delivered += 1
                    return self._garbage(None), False
                return None, False
            k = self._rng.randint(0, int(2 * self.per_frame))
            self._queue.extend(self._garbage(msg) for _ in range(k))
            self.garbage_delivered += k
            self._queue.append(msg)
        return self._queue.popleft(), False

    def shutdown(self) -> None:
        self._bus.shutdown()
        super().shutdown()


class SpyObserver:
    """Stands in for the TCU's observer and records every `step(u, y)`."""

    x_hat0 = np.zeros(2)

    def __init__(self):
        self.steps: list = []

    def reset(self, x_hat0=None) -> None:
        self.steps = []

    def step(self, u, y):
        self.steps.append((u, y))
        return np.zeros(2)


def fuzz_tcu(n_frames: int, seed: int, per_frame: float = 25.0, n_ticks: int = 400) -> Report:
    """Lockstep trials of a TcuNode with a real EcuNode while at least `n_frames`
    garbage frames reach the TCU."""
    from clutch_ilc.config.loader import load_config
    from clutch_ilc.config.factory import make_plant
    from clutch_ilc.tcu.node import BusError, TcuNode
    from firmware_sim.ecu_node import EcuNode

    report = Report("tcu")
    t0 = time.perf_counter()
    rng = random.Random(seed)
    layout = Layout(Codec())
    factory = FrameFactory(rng, layout)
    torque_lo, torque_hi = factory.codec.signal_range(MEAS, "ClutchMeas_Torque")
    ecu_ids = {layout.id_of[MEAS], layout.id_of[STATUS]}

    def garbage(real):
        while True:
            if real is not None and rng.random() < 0.3:
                kind = "bit_flip_of_real"
                msg = factory.flipped(real, rng.randint(1, 3))
            else:
                kind = factory.kind()
                msg = factory.frame(kind)
            if msg.arbitration_id in ecu_ids and layout.intact(msg) is not None:
                report.stats["e2e_intact_not_used_as_garbage"] += 1
                continue
            report.kinds[kind] += 1
            return msg

    cfg = load_config(None)
    ch = f"fuzz-tcu-{seed}-{time.perf_counter_ns()}"
    clock = ManualClock()
    tcu_bus, ecu_bus, listener = FastVirtualBus(channel=ch), FastVirtualBus(channel=ch), FastVirtualBus(channel=ch)
    bus = MixingBus(tcu_bus, garbage, rng, per_frame)
    ecu = EcuNode(ecu_bus, make_plant(cfg), clock)
    observer = SpyObserver()
    tcu = TcuNode(bus, clock, observer, Ts=cfg.trial.Ts, pump=ecu.service)
    decoder = Codec()
    try:
        ecu.poll()
        tcu.wait_for_ecu(1.0)
        trial = 0
        while bus.garbage_delivered < n_frames:
            trial += 1
            u = np.clip(np.cumsum(np.asarray([rng.gauss(0.0, 20.0) for _ in range(n_ticks)])) + 400.0,
                        0.0, 1200.0)
            if trial % 5 == 0:
                u[rng.randrange(n_ticks)] = 1200.0
                u[rng.randrange(n_ticks)] = 0.0
            try:
                result = tcu.run_trial(trial, u)
            except BusError as exc:
                report.stats[f"trials_ended.{getattr(exc, 'reason', type(exc).__name__)}"] += 1
                result = None
            except Exception as exc:
                report.violate("exception", f"run_trial raised {type(exc).__name__}: {exc}")
                break
            meas = _meas_by_tick(listener, decoder)
            if result is None:
                continue
            report.stats["trials_done"] += 1
            steps = observer.steps
            if len(steps) != n_ticks:
                report.violate("observer_steps", f"trial {trial}: {len(steps)} steps for {n_ticks} ticks")
            came = np.isfinite(result.arrival_s)  # a missing sample is bridged (the TCU's rule), not checked
            report.stats["samples_missing"] += int((~came).sum())
            for k, (uk, yk) in enumerate(steps):
                report.stats["observer_values_checked"] += 1
                if not (np.isfinite(uk) and np.isfinite(yk) and torque_lo <= yk <= torque_hi):
                    report.violate("observer_value_invalid", f"trial {trial} tick {k}: step({uk!r}, {yk!r})")
                elif uk != u[k]:
                    report.violate("observer_current", f"trial {trial} tick {k}: u {uk!r}, commanded {u[k]!r}")
                elif k < n_ticks and came[k] and yk != meas.get(k):
                    report.violate("observer_measurement", f"trial {trial} tick {k}: y {yk!r}, "
                                                           f"the ECU sent {meas.get(k)!r}")
            sent = np.array([meas.get(k, np.nan) for k in range(n_ticks)])
            if not np.array_equal(result.torque_meas[came], sent[came]):
                report.violate("stored_measurement", f"trial {trial}: torque_meas differs from the ECU's")
    except Exception as exc:
        report.violate("exception", f"{type(exc).__name__}: {exc}")
    finally:
        bus.shutdown()
        ecu_bus.shutdown()
        listener.shutdown()
    report.frames = bus.garbage_delivered
    report.seconds = time.perf_counter() - t0
    return report


def _meas_by_tick(listener, decoder) -> dict:
    """{tick k: torque} of the ECU_ClutchMeas frames on the wire since the last call,
    one trial's (a resent answer repeats its tick; ticks come in order, so k mod 32 unwraps)."""
    meas, k, last = {}, -1, None
    while (m := listener.recv(timeout=0.0)) is not None:
        d = decoder.decode(m)
        if d.name == MEAS:
            tick = d.signals["ClutchMeas_Tick"]
            if tick != last:
                k, last = k + 1, tick
            meas[k] = d.signals["ClutchMeas_Torque"]
    return meas


# ---- the command line --------------------------------------------------------
PARTS = ("codec", "ecu", "tcu")


def run(frames: int, seed: int, parts=PARTS):
    """The report of each part, as it finishes (the ECU's frames split between
    lockstep and real time)."""
    if "codec" in parts:
        yield fuzz_codec(frames, seed)
    if "ecu" in parts:
        yield fuzz_ecu(frames // 2, seed, realtime=False)
        yield fuzz_ecu(frames - frames // 2, seed + 1, realtime=True)
    if "tcu" in parts:
        yield fuzz_tcu(frames, seed)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, default=100_000, help="frames per part (default 100000)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--part", action="append", choices=PARTS, help="run only this part (repeatable)")
    p.add_argument("--json", action="store_true", help="print the counts as JSON")
    args = p.parse_args(argv)
    if args.frames < 1:
        p.error("--frames must be >= 1")
    logging.basicConfig(level=logging.ERROR)  # the ECU warns at every safe state: thousands here
    bad = known = 0
    for r in run(args.frames, args.seed, tuple(args.part or PARTS)):
        bad += sum(v for k, v in r.violation_counts.items() if k not in KNOWN_BUGS)
        known += sum(v for k, v in r.violation_counts.items() if k in KNOWN_BUGS)
        if args.json:
            print(json.dumps(r.as_dict(), sort_keys=True), flush=True)
            continue
        print(f"{r.part}: {r.frames} frames in {r.seconds:.1f} s"
              + "".join(f", {k} {v}" for k, v in sorted(r.stats.items())))
        print("  kinds: " + ", ".join(f"{k} {v}" for k, v in sorted(r.kinds.items())))
        if r.statuses:
            print("  statuses: " + ", ".join(f"{k} {v}" for k, v in sorted(r.statuses.items())))
        for v in r.violations:
            print("  " + v.line())
        if r.violation_counts:
            print("  VIOLATIONS: " + ", ".join(f"{k} {v}" for k, v in sorted(r.violation_counts.items())))
        sys.stdout.flush()
    if not bad and not known:
        print("fuzz: OK, no exception escaped and no invalid value got through")
    else:
        print(f"fuzz: FAILED, {bad + known} violations"
              + (f" ({known} of a known bug: {', '.join(sorted(KNOWN_BUGS))})" if known else ""))
    return 1 if bad or known else 0


if __name__ == "__main__":
    sys.exit(main())
