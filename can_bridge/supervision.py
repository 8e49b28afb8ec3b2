"""E2E supervision of one received message (models: the AUTOSAR E2E state
machine; opendbc's parser, where a frame with a bad counter or checksum never
updates a value and a timeout is a multiple of the period).

Per frame, `check(decoded, now)` says whether its values may be used:

- refused: a failed CRC (wrong Data ID included: it fails the CRC), a wrong
  DLC, a value outside the DBC range, an undecodable frame; or a counter that
  is not 1..`max_counter_step` ahead of the last *accepted* frame's (step 1
  = in sequence, 2 = one frame lost): a repeat (0), a late frame overtaken by
  newer ones (a step of 15, 14, ...), or a jump;
- accepted otherwise, including the very first frame (any counter), and the
  second of two frames in sequence with each other after a jump: the sender
  restarted, the new sequence is the reference (one frame lost to it).

The counter reference is the supervisor's own last accepted counter, not the
codec's last received one, so a late frame is refused without spoiling the
frames after it.

Per message, a state: "no_data" (nothing valid since `restart`), "valid", or
"invalid": entered after `invalid_after` refused frames in a row, or when no
accepted frame came for `timeout_s` (`poll(now)`); left after `valid_after`
accepted frames in a row.  A refused frame is never used, whatever the state.
The node decides what a state means (the ECU's safe state, the TCU's abort).
"""
from __future__ import annotations

from dataclasses import dataclass

#: decode statuses whose frame is not to be used (can_bridge.codec.STATUSES)
REFUSED = frozenset({"bad_crc", "bad_dlc", "out_of_range", "undecodable", "remote", "error_frame"})


@dataclass(frozen=True)
class SupervisionSettings:
    """Thresholds of `MessageSupervisor` (stated here, tested in tests/test_supervision.py).

    max_counter_step : largest accepted alive-counter step (1 = in sequence;
        2 accepts one lost frame in between).
    invalid_after : refused frames in a row that make the message invalid.
    valid_after : accepted frames in a row that make an invalid message valid again.
    """

    max_counter_step: int = 2
    invalid_after: int = 3
    valid_after: int = 3


class MessageSupervisor:
    """Supervision of one message; `timeout_s` None = no timeout (event messages)."""

    def __init__(self, name: str, timeout_s: float | None, settings: SupervisionSettings = SupervisionSettings()):
        self.name, self.timeout_s, self.settings = name, timeout_s, settings
        self.state = "no_data"
        self.reason = None          # why it is invalid: "timeout" or the last refusal
        self.refused = 0            # frames refused since creation
        self.last_refusal = None    # why the last checked frame was refused (None: accepted)
        self._bad_run = self._good_run = 0
        self._deadline = None
        self._last_ok = None        # counter of the last accepted frame
        self._last_rx = None        # counter of the last frame that passed the CRC

    def restart(self, now: float) -> None:
        """Supervise anew from `now` (e.g. a trial start): no data yet, timeout armed."""
        self.state, self.reason = "no_data", None
        self._bad_run = self._good_run = 0
        self._deadline = None if self.timeout_s is None else now + self.timeout_s

    def disarm(self) -> None:
        """No timeout until the next `restart` (e.g. outside a trial)."""
        self._deadline = None

    def refusal(self, d) -> str | None:
        """Why the frame `d` (a can_bridge Decoded) must not be used, or None
        (looks at the counter reference; does not change it)."""
        if d.status in REFUSED:
            return d.status
        if getattr(d, "out_of_range", ()):  # also when the counter status came first
            return "out_of_range"
        c = d.counter
        if c is None or self._last_ok is None:
            return None
        step = (c - self._last_ok) % 16
        if 1 <= step <= self.settings.max_counter_step:
            return None
        if self._last_rx is not None and (c - self._last_rx) % 16 == 1 and self._last_rx != self._last_ok:
            return None  # two in sequence after a jump: resynchronise
        return "counter_repeated" if step == 0 else "counter_jump"

    def check(self, d, now: float) -> bool:
        """Account for frame `d` of this message at `now`; True if its values may be used."""
        why = self.last_refusal = self.refusal(d)
        if d.status not in REFUSED and not getattr(d, "out_of_range", ()) and d.counter is not None:
            self._last_rx = d.counter
            if why is None:
                self._last_ok = d.counter
        if why is not None:
            self.refused += 1
            self._good_run = 0
            self._bad_run += 1
            if self._bad_run >= self.settings.invalid_after:
                self.state, self.reason = "invalid", why
            return False
        self._bad_run = 0
        self._good_run += 1
        if self._deadline is not None:
            self._deadline = now + self.timeout_s
        if self.state == "no_data" or (self.state == "invalid" and self._good_run >= self.settings.valid_after):
            self.state, self.reason = "valid", None
        return True

    def poll(self, now: float) -> str:
        """The state at `now`, after the timeout check."""
        if self._deadline is not None and now > self._deadline and self.state != "invalid":
            self.state, self.reason = "invalid", "timeout"
        return self.state
