"""The per-message E2E supervision state machine (can_bridge.supervision)."""
from __future__ import annotations

from can_bridge import Codec
from can_bridge.supervision import MessageSupervisor, SupervisionSettings

MEAS = "ECU_ClutchMeas"


class Frames:
    """Real frames of ECU_ClutchMeas through a sender codec and a receiver codec."""

    def __init__(self):
        self.tx, self.rx = Codec(), Codec()

    def make(self, counter=None, corrupt=False):
        signals = {"ClutchMeas_Torque": 10.0, "ClutchMeas_Tick": 0}
        if counter is not None:
            signals["ClutchMeas_Counter"] = counter
        msg = self.tx.encode(MEAS, signals)
        if corrupt:
            msg.data[1] ^= 0x80
        return self.rx.decode(msg)


def test_first_frame_any_counter_then_in_sequence_or_one_lost():
    f, sup = Frames(), MessageSupervisor(MEAS, None)
    assert sup.state == "no_data"
    assert sup.check(f.make(counter=9), 0.0) and sup.state == "valid"
    assert sup.check(f.make(counter=10), 0.0)
    assert sup.check(f.make(counter=12), 0.0)          # one lost: step 2 accepted
    assert not sup.check(f.make(counter=12), 0.0)      # repeated
    assert sup.refused == 1


def test_a_late_frame_is_refused_without_spoiling_the_next():
    f, sup = Frames(), MessageSupervisor(MEAS, None)
    for c in (1, 2, 4, 5):
        assert sup.check(f.make(counter=c), 0.0)
    assert not sup.check(f.make(counter=3), 0.0)       # overtaken: step 14
    assert sup.check(f.make(counter=6), 0.0)           # still in sequence with 5


def test_a_restarted_sender_is_followed_after_two_frames_in_sequence():
    f, sup = Frames(), MessageSupervisor(MEAS, None)
    for c in (7, 8, 9):
        sup.check(f.make(counter=c), 0.0)
    assert not sup.check(f.make(counter=0), 0.0)       # jump
    assert sup.check(f.make(counter=1), 0.0)           # 0, 1 in sequence: the new reference
    assert sup.check(f.make(counter=2), 0.0)


def test_invalid_after_three_refused_in_a_row_valid_after_three_good():
    f, sup = Frames(), MessageSupervisor(MEAS, None, SupervisionSettings(invalid_after=3, valid_after=3))
    sup.check(f.make(), 0.0)
    for _ in range(2):
        assert not sup.check(f.make(corrupt=True), 0.0)
    assert sup.state == "valid"
    assert not sup.check(f.make(corrupt=True), 0.0)
    assert (sup.state, sup.reason) == ("invalid", "bad_crc")
    # three frames lost to the CRC: the next one jumps by 4 and is refused; with the one after it
    # in sequence the supervisor resynchronises, and good frames are used at once
    assert not sup.check(f.make(), 0.0)
    assert sup.check(f.make(), 0.0) and sup.check(f.make(), 0.0)
    assert sup.state == "invalid"
    assert sup.check(f.make(), 0.0) and sup.state == "valid"


def test_timeout_is_a_multiple_of_the_cycle_from_the_last_accepted_frame():
    f, sup = Frames(), MessageSupervisor(MEAS, 0.005)
    sup.restart(0.0)
    assert sup.poll(0.005) == "no_data"
    assert sup.poll(0.0051) == "invalid" and sup.reason == "timeout"
    sup.restart(1.0)
    sup.check(f.make(), 1.002)
    assert sup.poll(1.007) == "valid"
    assert not sup.check(f.make(corrupt=True), 1.0071)  # a refused frame does not re-arm it
    assert sup.poll(1.0072) == "invalid"
    sup.disarm()
    sup.restart(2.0)
    sup.disarm()
    assert sup.poll(99.0) == "no_data"
