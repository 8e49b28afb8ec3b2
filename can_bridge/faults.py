"""Fault injection on the bus: a `can.BusABC` wrapper that drops,
corrupts, delays, duplicates and reorders the frames a node sends and
receives, reproducibly, for tests and bench rehearsals.

`FaultyBus(bus, spec, clock)` sits between a node and its bus, like
`RecordingBus`; the node does not know it is there.  `FaultSpec` says what it
does, parsed from the CLI's ``--inject`` text::

    drop=0.01,corrupt=0.001,delay_ms=2,duplicate=0.001,reorder=0.001,seed=7

Keys (any subset, any order; every fault defaults to off):

=============  ==========================================================
drop=P         a frame is discarded with probability P (0..1)
corrupt=P      one bit of the frame is flipped with probability P
duplicate=P    the frame is delivered twice, back to back, with probability P
reorder=P      the frame swaps places with the next frame of its direction
               with probability P
delay_ms=D     a delayed frame is held D ms on the injected clock (>= 0)
delay=P        the share of frames delayed when delay_ms > 0 (default 1:
               every frame, i.e. a latency of D ms)
reorder_ms=R   the longest a frame held for reordering waits for a frame to
               swap with (default 1 ms, one tick) before it goes out alone
seed=S         integer >= 0 (default 0): the same seed, the same faults
direction=X    tx (frames the node sends), rx (frames it receives) or both
               (default)
=============  ==========================================================

Exact semantics (a contract: the tests replay it draw by draw):

* **Streams.**  Each direction has its own generator,
  ``numpy.random.default_rng([seed, 0])`` for the frames the node sends (tx)
  and ``default_rng([seed, 1])`` for the frames it receives (rx), and draws
  exactly six uniforms u0..u5 in [0, 1) per frame entering the injector,
  whatever happens to the frame (a direction left out by ``direction``, or a
  spec without faults, draws nothing).  So a run is repeatable for a seed and a
  given frame sequence, the two directions do not disturb each other, and a
  larger probability of one fault applies it to a superset of the frames
  (u < P is monotonic in P) while leaving every other fault where it was.
* **Order of the faults on one frame**: drop (u0 < drop: gone, nothing else
  happens to it); corrupt (u1 < corrupt); duplicate (u2 < duplicate);
  delay (u4 < delay, when delay_ms > 0); reorder (u3 < reorder).
* **corrupt** flips bit ``b = floor(u5 * 8 * len(data))`` of the payload,
  numbered as DBC start bits are (byte b // 8, bit b % 8 from the least
  significant).  A frame without payload bytes (DLC 0, a remote frame, an
  error frame) gets bit ``floor(u5 * L)`` of its arbitration ID flipped
  instead, L = 11 for a standard ID, 29 for an extended one, so every frame
  counted as corrupted was changed.  The node's own message object is never
  modified: a corrupted or duplicated frame is a copy.
* **duplicate**: both copies carry the same (possibly corrupted) bytes and
  go out together; delay and reorder act on the pair.
* **delay**: the frame is held until ``clock.now() >= t_in + delay_ms``,
  t_in the injected clock's time when it entered, and released on the next
  call made once it is due (`send` or `recv` for a tx frame, `recv` for an rx
  frame; a held frame is never released early).  Frames not delayed pass at once, so with delay < 1 a delayed
  frame is overtaken; with delay = 1 every frame is held equally long and
  the order is kept.  `recv(timeout)` waits on the wrapped bus no longer than
  until the earliest held frame is due, so a frame that becomes due within
  the timeout is returned in time (on a `ManualClock`, which stands still
  while the wall clock runs, it becomes due only when the test moves the
  clock, and `recv` returns None after its timeout as a silent bus would).
* **reorder**: the frame (and its duplicate) is held back and released right
  after the next frame of its direction that goes out (or when its own delay
  ends, if that is later); the two swap places.
  One frame is held back at a time: a frame drawn for reordering while one
  is already held is not held, and is the one that overtakes.  If no frame
  goes out within reorder_ms of the held frame's due time, it goes out alone,
  late (in lockstep nothing follows a command until it is answered, so
  without this bound a reordered command would stall the trial until the
  TCU's timeout).  Counted when the frame is held back.
* **Where**: the tx faults act in `send` (the wrapped bus's `send` is called
  for each frame when it is released, possibly during a later `recv`); the
  rx faults act on frames as `recv` takes them from the wrapped bus.  Held tx
  frames are sent by `shutdown()` (they were on their way); held rx frames
  are discarded.

`FaultyBus.counts` counts each fault applied, over both directions;
`FaultyBus.direction_counts` has them per direction, with the number of
frames that entered the injector (``frames``).  No fault spec or an empty
one leaves frames untouched.
"""
from __future__ import annotations

import heapq
import math
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, fields

import can
import numpy as np

from can_bridge.clock import MonotonicClock
from can_bridge.errors import FaultSpecError

#: The faults, in the order they act on a frame; `FaultyBus.counts` keys.
FAULTS = ("drop", "corrupt", "duplicate", "delay", "reorder")
DIRECTIONS = ("both", "tx", "rx")
_PROBABILITIES = ("drop", "corrupt", "duplicate", "reorder", "delay")
_TIMES = ("delay_ms", "reorder_ms")
#: The accepted form, as every `FaultSpecError` ends.
FORM = ("accepted: KEY=VALUE,... with drop, corrupt, duplicate, reorder, delay in 0..1, "
        "delay_ms, reorder_ms >= 0, seed an integer >= 0, direction tx|rx|both, "
        "e.g. drop=0.01,corrupt=0.001,delay_ms=2,duplicate=0.001,reorder=0.001,seed=7")


@dataclass(frozen=True)
class FaultSpec:
    """What a `FaultyBus` does to frames (see the module docstring for the rules).

    drop, corrupt, duplicate, reorder : probability per frame, 0..1.
    delay_ms : hold time of a delayed frame [ms], >= 0 (0: no delay).
    delay : probability that a frame is delayed when delay_ms > 0, 0..1.
    reorder_ms : longest wait of a frame held for reordering [ms], >= 0.
    seed : integer >= 0.  direction : "both", "tx" or "rx".
    """

    drop: float = 0.0
    corrupt: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    delay_ms: float = 0.0
    delay: float = 1.0
    reorder_ms: float = 1.0
    seed: int = 0
    direction: str = "both"

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            problem = _problem(f.name, value)
            if problem is not None:
                raise FaultSpecError(f"{f.name}={value!r}: {problem} ({FORM})")
            if f.name in _PROBABILITIES or f.name in _TIMES:
                object.__setattr__(self, f.name, float(value))
            elif f.name == "seed":
                object.__setattr__(self, f.name, int(value))

    @classmethod
    def parse(cls, text: str) -> "FaultSpec":
        """The spec of ``"drop=0.01,corrupt=0.001,delay_ms=2,...,seed=7"``.

        Raises
        ------
        FaultSpecError
            Empty text, an item without ``=``, an unknown or repeated key, a
            value that is not a number (or not an integer for seed), a
            probability outside 0..1, a negative or infinite time; one line
            naming the item and the accepted form.
        """
        if not isinstance(text, str) or not text.strip():
            raise FaultSpecError(f"empty fault spec ({FORM})")
        known = {f.name for f in fields(cls)}
        values: dict = {}
        for item in text.split(","):
            key, sep, raw = (part.strip() for part in item.partition("="))
            if not sep or not key or not raw:
                raise FaultSpecError(f"{item.strip()!r}: expected KEY=VALUE ({FORM})")
            if key not in known:
                raise FaultSpecError(f"{key!r}: unknown key ({FORM})")
            if key in values:
                raise FaultSpecError(f"{key!r}: given twice ({FORM})")
            if key == "direction":
                value = raw
            elif key == "seed":
                try:
                    value = int(raw, 10)
                except ValueError:
                    raise FaultSpecError(f"seed={raw}: not an integer ({FORM})") from None
            else:
                try:
                    value = float(raw)
                except ValueError:
                    raise FaultSpecError(f"{key}={raw}: not a number ({FORM})") from None
                if not math.isfinite(value):
                    raise FaultSpecError(f"{key}={raw}: not a finite number ({FORM})")
            problem = _problem(key, value)
            if problem is not None:
                raise FaultSpecError(f"{key}={raw}: {problem} ({FORM})")  # as the user wrote it
            values[key] = value
        return cls(**values)

    @property
    def active(self) -> bool:
        """Whether the spec changes anything at all."""
        return bool(self.drop or self.corrupt or self.duplicate or self.reorder
                    or (self.delay_ms and self.delay))

    def __str__(self) -> str:
        """The canonical ``--inject`` text of this spec (defaults left out but seed)."""
        default = FaultSpec()
        parts = [f"{f.name}={getattr(self, f.name)!r}" for f in fields(self)
                 if f.name not in ("seed", "direction") and getattr(self, f.name) != getattr(default, f.name)]
        if self.direction != default.direction:
            parts.append(f"direction={self.direction}")
        return ",".join(parts + [f"seed={self.seed}"])


def _is_real(value) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float, np.integer, np.floating))


def _problem(name: str, value) -> str | None:
    """What is wrong with `value` for field `name`, or None."""
    if name in _PROBABILITIES:
        if not _is_real(value) or not 0.0 <= value <= 1.0:
            return "a probability must be a number in 0..1"
    elif name in _TIMES:
        if not _is_real(value) or not (math.isfinite(value) and value >= 0.0):
            return "a time must be a finite number of ms >= 0"
    elif name == "seed":
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
            return "must be an integer >= 0"
    elif name == "direction" and value not in DIRECTIONS:
        return "must be tx, rx or both"
    return None


def _copy(msg: can.Message, data=None, arbitration_id=None) -> can.Message:
    return can.Message(
        timestamp=msg.timestamp, arbitration_id=msg.arbitration_id if arbitration_id is None else arbitration_id,
        is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
        is_error_frame=msg.is_error_frame, channel=msg.channel, dlc=msg.dlc,
        data=bytearray(msg.data if data is None else data), is_fd=msg.is_fd, is_rx=msg.is_rx,
        bitrate_switch=msg.bitrate_switch, error_state_indicator=msg.error_state_indicator, check=False)


def corrupted(msg: can.Message, u: float) -> can.Message:
    """A copy of `msg` with one bit flipped, chosen by `u` in [0, 1) (module docstring)."""
    data = msg.data if msg.data is not None else b""
    if len(data) and not msg.is_remote_frame and not msg.is_error_frame:
        bit = int(u * 8 * len(data))
        flipped = bytearray(data)
        flipped[bit // 8] ^= 1 << (bit % 8)
        return _copy(msg, data=flipped)
    bit = int(u * (29 if msg.is_extended_id else 11))
    return _copy(msg, arbitration_id=msg.arbitration_id ^ (1 << bit))


class _Direction:
    """The faults of one direction: its generator, held frames and counts."""

    def __init__(self, spec: FaultSpec, index: int, enabled: bool):
        self.spec = spec
        self.enabled = enabled and spec.active
        self.rng = np.random.default_rng([spec.seed, index])
        self.delay_s = spec.delay_ms * 1e-3
        self.reorder_s = spec.reorder_ms * 1e-3
        self.counts: Counter = Counter()
        self.held: list = []     # heap of (due, seq, copy index, frame)
        self.slot = None         # held back for a swap: (seq, due, deadline, frames)
        self.seq = 0
        self._draws: list = []   # the stream's next uniforms, drawn 256 frames at a time
        self._next_draw = 0

    def _uniforms(self) -> list:
        """u0..u5 of the next frame: rows of ``rng.random((256, 6))``, the same
        numbers as six draws per frame (numpy fills arrays in stream order)."""
        if self._next_draw == len(self._draws):
            self._draws = self.rng.random((256, 6)).tolist()
            self._next_draw = 0
        self._next_draw += 1
        return self._draws[self._next_draw - 1]

    def next_due(self) -> float | None:
        """Earliest clock time at which a held frame may go out, None if none is held."""
        t = self.held[0][0] if self.held else None
        if self.slot is not None and (t is None or self.slot[2] < t):
            t = self.slot[2]
        return t

    def admit(self, msg: can.Message, now: float) -> list:
        """Apply the faults to `msg` entering at `now`; the frames now due, in order."""
        self.counts["frames"] += 1
        if not self.enabled:
            return [msg]  # nothing is ever held in a direction without faults
        spec = self.spec
        u = self._uniforms()
        if u[0] < spec.drop:
            self.counts["drop"] += 1
            return self.release(now)
        if u[1] < spec.corrupt:
            msg = corrupted(msg, u[5])
            self.counts["corrupt"] += 1
        frames = [msg]
        if u[2] < spec.duplicate:
            frames.append(_copy(msg))
            self.counts["duplicate"] += 1
        due = now
        if self.delay_s > 0.0 and u[4] < spec.delay:
            due = now + self.delay_s
            self.counts["delay"] += 1
        if u[3] < spec.reorder and self.slot is None:
            self.counts["reorder"] += 1
            self.slot = (self.seq, due, due + self.reorder_s, frames)
            self.seq += 1
            return self.release(now)
        return self._queue(frames, due, now)

    def _queue(self, frames: list, due: float, now: float) -> list:
        for i, frame in enumerate(frames):
            heapq.heappush(self.held, (due, self.seq, i, frame))
        self.seq += 1
        return self.release(now)

    def release(self, now: float) -> list:
        """Every held frame due at `now`, in the order they go out."""
        out = []
        while True:
            if self.held and self.held[0][0] <= now:
                _, seq, _, frame = heapq.heappop(self.held)
                out.append(frame)
                if self.slot is not None and self.slot[0] < seq:
                    # a later frame went out: the held-back one follows it (or, if it is
                    # itself still delayed, goes out when due)
                    slot_seq, slot_due, _, frames = self.slot
                    self.slot = None
                    for i, f in enumerate(frames):
                        heapq.heappush(self.held, (slot_due, slot_seq, i, f))
                continue
            if self.slot is not None and self.slot[2] <= now:
                out.extend(self.slot[3])  # nothing came to swap with: out alone, late
                self.slot = None
                continue
            return out

    def pending(self) -> list:
        """Every held frame, in the order it would have gone out; the direction is emptied."""
        rest = [f for *_, f in sorted(self.held, key=lambda e: e[:3])]
        if self.slot is not None:
            rest.extend(self.slot[3])
        self.held, self.slot = [], None
        return rest


class FaultyBus(can.BusABC):
    """`bus` with the faults of `spec` applied to every frame sent and received.

    Parameters
    ----------
    bus : can.BusABC, the node's bus.
    spec : FaultSpec (or its text, parsed with `FaultSpec.parse`).
    clock : object with `now()` [s] (can_bridge.clock); default `MonotonicClock`.
        Give the node's own clock, so delays run on the node's time.

    Thread-safe in python-can's usual way (one thread receiving, others
    sending): the fault state is under a lock that is never held while the
    wrapped bus blocks.
    """

    def __init__(self, bus: can.BusABC, spec: FaultSpec | str, clock=None):
        if isinstance(spec, str):
            spec = FaultSpec.parse(spec)
        self._bus = bus
        self.spec = spec
        self.clock = clock if clock is not None else MonotonicClock()
        self._tx = _Direction(spec, 0, spec.direction in ("both", "tx"))
        self._rx = _Direction(spec, 1, spec.direction in ("both", "rx"))
        self._ready: deque = deque()  # rx frames released, not yet returned by recv
        self._lock = threading.Lock()
        self.channel_info = f"{bus.channel_info} (faults {spec})"
        super().__init__(channel=None)

    @property
    def counts(self) -> dict[str, int]:
        """Faults applied so far, over both directions, by fault (`FAULTS`)."""
        return {name: self._tx.counts[name] + self._rx.counts[name] for name in FAULTS}

    @property
    def direction_counts(self) -> dict[str, dict[str, int]]:
        """``{"tx": {...}, "rx": {...}}``: per direction, the faults applied and the
        number of frames that entered the injector (``"frames"``)."""
        return {name: {key: d.counts[key] for key in ("frames",) + FAULTS}
                for name, d in (("tx", self._tx), ("rx", self._rx))}

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        with self._lock:
            out = self._tx.admit(msg, self.clock.now())
        for frame in out:
            self._bus.send(frame, timeout)

    def _flush_tx(self, now: float) -> None:
        with self._lock:
            out = self._tx.release(now) if self._tx.held or self._tx.slot else ()
        for frame in out:
            self._bus.send(frame)

    def _recv_internal(self, timeout: float | None):
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            now = self.clock.now()
            self._flush_tx(now)
            with self._lock:
                if self._rx.held or self._rx.slot:
                    self._ready.extend(self._rx.release(now))
                if self._ready:
                    return self._ready.popleft(), False
                due = [t for t in (self._tx.next_due(), self._rx.next_due()) if t is not None]
            wait = None if end is None else max(end - time.monotonic(), 0.0)
            if due:
                until_due = max(min(due) - now, 0.0)
                wait = until_due if wait is None else min(wait, until_due)
            msg = self._bus.recv(timeout=wait)
            if msg is not None:
                with self._lock:
                    self._ready.extend(self._rx.admit(msg, self.clock.now()))
                continue
            if end is not None and time.monotonic() >= end:
                now = self.clock.now()
                self._flush_tx(now)
                with self._lock:
                    self._ready.extend(self._rx.release(now))
                    return (self._ready.popleft() if self._ready else None), False

    def shutdown(self) -> None:
        """Send the held tx frames (they were on their way), discard the held rx
        frames, shut the wrapped bus down."""
        if self._is_shutdown:
            return
        try:
            with self._lock:
                rest = self._tx.pending()
                self._rx.pending()
                self._ready.clear()
            for frame in rest:
                try:
                    self._bus.send(frame)
                except can.CanError:  # a bus going down may refuse; the frames were in flight
                    break
        finally:
            self._bus.shutdown()
            super().shutdown()
