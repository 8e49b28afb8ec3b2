"""The clutch ECU node against SPEC §8.3, frame by frame, on a test-owned clock.

The test plays the TCU with raw frames through the codec and a ManualClock,
so every rule (lockstep order, refusals, status period, real-time deadlines)
is checked without wall-clock timing."""
from __future__ import annotations

import itertools

import numpy as np
import pytest

from can_bridge import Codec
from can_bridge.clock import ManualClock
from can_bridge.virtual import FastVirtualBus
from clutch_ilc.config.loader import load_config
from clutch_ilc.config.factory import make_plant
from firmware_sim.ecu_node import EcuNode

_channels = itertools.count()


@pytest.fixture
def rig():
    cfg = load_config(None)
    ch = f"ecu-test-{next(_channels)}"
    tcu_bus, ecu_bus = FastVirtualBus(channel=ch), FastVirtualBus(channel=ch)
    clock = ManualClock()
    plant = make_plant(cfg)

    def make(realtime=False):
        node = EcuNode(ecu_bus, plant, clock, realtime=realtime)
        return node

    class Rig:
        pass

    r = Rig()
    r.cfg, r.clock, r.plant, r.make, r.codec = cfg, clock, plant, make, Codec()
    r.tcu_bus = tcu_bus

    def send(name, **signals):
        tcu_bus.send(r.codec.encode(name, signals))

    def frames():
        out = []
        while (m := tcu_bus.recv(timeout=0.0)) is not None:
            out.append(r.codec.decode(m))
        return out

    r.send, r.frames = send, frames
    yield r
    tcu_bus.shutdown()
    ecu_bus.shutdown()


def start(r, node, trial=1, ticks=400):
    r.send("TCU_TrialCtrl", TrialCtrl_Request="start", TrialCtrl_Trial=trial, TrialCtrl_Ticks=ticks)
    node.service()


def cmd(r, node, tick, current=185.0):
    r.send("TCU_ClutchCmd", ClutchCmd_Current=current, ClutchCmd_Tick=tick)
    node.service()


def statuses(frames):
    return [f.signals for f in frames if f.name == "ECU_Status"]


def test_status_before_the_first_trial_is_idle_with_trial_zero(rig):
    node = rig.make()
    node.poll()
    (s,) = statuses(rig.frames())
    assert (s["Status_State"], s["Status_Trial"], s["Status_Fault"]) == ("idle", 0, "none")


def test_status_every_10_ms_and_at_once_on_start(rig):
    node = rig.make()
    node.poll()
    rig.frames()
    rig.clock.advance(0.0099)
    node.poll()
    assert statuses(rig.frames()) == []
    rig.clock.advance(0.0002)
    node.poll()
    assert len(statuses(rig.frames())) == 1
    start(rig, node, trial=3)
    (s,) = statuses(rig.frames())  # sent at once, not 10 ms later
    assert (s["Status_State"], s["Status_Trial"]) == ("running", 3)


def test_lockstep_trial_order_and_same_samples_as_the_direct_plant(rig):
    node = rig.make()
    start(rig, node, trial=2, ticks=50)
    rig.frames()
    u = np.linspace(150.0, 300.0, 50)
    seen = []
    for k in range(50):
        cmd(rig, node, k, u[k])
        seen.extend(rig.frames())
    names = [f.name for f in seen]
    # meas k, bench k, ... with no status between a measurement and its bench truth; done last
    assert names[:-1] == ["ECU_ClutchMeas", "ECU_BenchTruth"] * 50
    assert names[-1] == "ECU_Status" and seen[-1].signals["Status_State"] == "done"
    meas = np.array([f.signals["ClutchMeas_Torque"] for f in seen if f.name == "ECU_ClutchMeas"])
    true = np.array([f.signals["Bench_TorqueTrue"] for f in seen if f.name == "ECU_BenchTruth"])
    ticks = [f.signals["ClutchMeas_Tick"] for f in seen if f.name == "ECU_ClutchMeas"]
    assert ticks == [k % rig.codec.tick_modulus("ECU_ClutchMeas") for k in range(50)]
    direct = make_plant(rig.cfg)
    direct.reset(50, trial=2)
    rec = direct.run_trial(np.round(u, 1))  # the ECU applies the current as the DBC carries it
    np.testing.assert_allclose(meas, rec.torque_meas, atol=0.025 + 1e-9)
    np.testing.assert_allclose(true, rec.torque_true, atol=0.005 + 1e-9)


def test_commands_for_the_wrong_tick_or_outside_a_trial_are_not_applied(rig):
    node = rig.make()
    cmd(rig, node, 0)                       # no trial yet
    assert node.trial_rejected == 1 and node.counters.rejected_cmds == 1
    start(rig, node, ticks=10)
    rig.frames()
    cmd(rig, node, 1)                       # tick 0 is next
    assert not [f for f in rig.frames() if f.name == "ECU_ClutchMeas"]
    assert node.next_tick == 0 and node.trial_rejected == 1
    cmd(rig, node, 0)
    assert [f.name for f in rig.frames()][:1] == ["ECU_ClutchMeas"]
    rig.clock.advance(0.011)
    node.poll()
    (s,) = statuses(rig.frames())
    assert s["Status_RejectedCmds"] == 1


def test_start_with_no_ticks_is_refused_and_counted(rig):
    node = rig.make()
    start(rig, node, trial=5, ticks=0)
    assert node.state == "idle" and node.trial == 0 and node.counters.refused_starts == 1


def test_abort_stops_at_once_and_idle_only_leaves_done(rig):
    node = rig.make()
    start(rig, node, ticks=3)
    cmd(rig, node, 0, 400.0)
    rig.send("TCU_TrialCtrl", TrialCtrl_Request="idle", TrialCtrl_Trial=1, TrialCtrl_Ticks=3)
    node.service()
    assert node.state == "running"          # idle is ignored while running
    rig.frames()
    rig.send("TCU_TrialCtrl", TrialCtrl_Request="abort", TrialCtrl_Trial=1, TrialCtrl_Ticks=0)
    node.service()
    assert node.state == "idle" and node.current_ma == 0.0
    (s,) = statuses(rig.frames())
    assert (s["Status_State"], s["Status_Trial"]) == ("idle", 1)   # keeps the last trial's number
    start(rig, node, trial=2, ticks=1)
    cmd(rig, node, 0)
    assert node.state == "done" and node.current_ma == 0.0
    rig.send("TCU_TrialCtrl", TrialCtrl_Request="idle", TrialCtrl_Trial=2, TrialCtrl_Ticks=0)
    node.service()
    assert node.state == "idle"


def test_start_while_running_restarts_with_the_new_trial(rig):
    node = rig.make()
    start(rig, node, trial=1, ticks=20)
    for k in range(5):
        cmd(rig, node, k)
    start(rig, node, trial=7, ticks=20)
    assert (node.state, node.trial, node.next_tick) == ("running", 7, 0)
    assert rig.plant.trial == 7 and rig.plant.tick_index == 0


def test_a_frame_with_a_bad_crc_is_dropped(rig):
    node = rig.make()
    start(rig, node, ticks=5)
    msg = rig.codec.encode("TCU_ClutchCmd", {"ClutchCmd_Current": 185.0, "ClutchCmd_Tick": 0})
    msg.data[1] ^= 0x01
    rig.tcu_bus.send(msg)
    node.service()
    assert node.next_tick == 0 and node.counters.dropped_frames["bad_crc"] == 1


def test_realtime_ticks_on_the_clock_count_deadline_misses(rig):
    node = rig.make(realtime=True)
    start(rig, node, ticks=4)
    rig.frames()
    cmd(rig, node, 0, 200.0)                 # ahead of tick 0 (starts one tick after the start)
    rig.clock.advance(0.001)
    node.poll()                              # tick 0 on time
    assert node.next_tick == 1 and node.trial_misses == 0 and node.current_ma == 200.0
    rig.clock.advance(0.001)
    node.poll()                              # tick 1: no command -> held value, a miss
    assert node.next_tick == 2 and node.trial_misses == 1 and node.current_ma == 200.0
    cmd(rig, node, 1, 250.0)                 # late for tick 1: replaces the held value
    assert node.current_ma == 250.0
    cmd(rig, node, 2, 300.0)
    rig.clock.advance(0.002)
    node.poll()                              # ticks 2 and 3 are due
    assert node.state == "done" and node.trial_misses == 2
    frames = rig.frames()
    assert [f.signals["ClutchMeas_Tick"] for f in frames if f.name == "ECU_ClutchMeas"] == [0, 1, 2, 3]
    s = statuses(frames)[-1]
    assert (s["Status_State"], s["Status_DeadlineMisses"]) == ("done", 2)


# ---- supervision and the safe state ----

from firmware_sim.ecu_node import CMD_TIMEOUT_TICKS, LOCKSTEP_CMD_TIMEOUT_S  # noqa: E402


def test_realtime_command_stream_cut_gives_0_ma_within_the_reaction_time(rig):
    node = rig.make(realtime=True)
    start(rig, node, ticks=400)
    for k in range(10):
        cmd(rig, node, k, 300.0)
        rig.clock.advance(0.001)
        node.poll()
    assert node.state == "running" and node.current_ma == 300.0
    last_valid = rig.clock.now()
    while node.state == "running":
        rig.clock.advance(0.001)
        node.poll()
        assert rig.clock.now() - last_valid <= (CMD_TIMEOUT_TICKS + 1) * 0.001 + 1e-9
    assert (node.state, node.fault, node.current_ma) == ("safe_state", "cmd_timeout", 0.0)
    s = statuses(rig.frames())[-1]
    assert (s["Status_State"], s["Status_Fault"]) == ("safe_state", "cmd_timeout")
    ticks_before = node.next_tick
    cmd(rig, node, ticks_before)                  # commands no longer apply
    rig.clock.advance(0.005)
    node.poll()
    assert node.next_tick == ticks_before and node.current_ma == 0.0
    rig.send("TCU_TrialCtrl", TrialCtrl_Request="abort", TrialCtrl_Trial=1, TrialCtrl_Ticks=0)
    node.service()
    assert node.state == "safe_state"             # only a new start leaves it
    start(rig, node, trial=2, ticks=400)
    assert (node.state, node.fault) == ("running", "none")


def test_lockstep_command_timeout_is_two_seconds(rig):
    node = rig.make()
    start(rig, node, ticks=400)
    cmd(rig, node, 0)
    rig.clock.advance(LOCKSTEP_CMD_TIMEOUT_S - 0.01)
    node.poll()
    assert node.state == "running"
    rig.clock.advance(0.02)
    node.poll()
    assert (node.state, node.fault) == ("safe_state", "cmd_timeout")


def _bad_cmd(rig, node, tick):
    msg = rig.codec.encode("TCU_ClutchCmd", {"ClutchCmd_Current": 185.0, "ClutchCmd_Tick": tick})
    msg.data[2] ^= 0x10
    rig.tcu_bus.send(msg)
    node.service()


def test_three_invalid_commands_in_a_row_give_the_safe_state_two_do_not(rig):
    node = rig.make()
    start(rig, node, ticks=400)
    _bad_cmd(rig, node, 0)
    _bad_cmd(rig, node, 0)
    cmd(rig, node, 0)
    assert node.state == "running" and node.next_tick == 1
    for _ in range(3):
        _bad_cmd(rig, node, 1)
    assert (node.state, node.fault, node.current_ma) == ("safe_state", "cmd_invalid", 0.0)
    assert node.next_tick == 1  # no refused frame ever reached the plant


def test_a_duplicated_start_does_not_restart_the_trial(rig):
    node = rig.make()
    msg = rig.codec.encode("TCU_TrialCtrl", {"TrialCtrl_Request": "start", "TrialCtrl_Trial": 1,
                                             "TrialCtrl_Ticks": 400})
    rig.tcu_bus.send(msg)
    node.service()
    for k in range(3):
        cmd(rig, node, k)
    rig.tcu_bus.send(msg)  # the same frame again: same counter
    node.service()
    assert node.next_tick == 3 and node.counters.dropped_frames["counter_repeated"] == 1


def test_lockstep_repeats_the_answer_to_a_resent_command(rig):
    node = rig.make()
    start(rig, node, ticks=10)
    rig.frames()
    cmd(rig, node, 0, 200.0)
    first = [(f.name, f.signals) for f in rig.frames()]
    tick_before = rig.plant.tick_index
    cmd(rig, node, 0, 200.0)  # the answer was lost: the TCU asks again
    again = [(f.name, f.signals) for f in rig.frames()]
    assert [n for n, _ in again] == ["ECU_ClutchMeas", "ECU_BenchTruth"]
    def values(frames):  # a new transmission: new counter and CRC, the same values
        return [{k: v for k, v in s.items() if not k.endswith(("_Counter", "_CRC"))} for _, s in frames]

    assert values(again) == values(first)
    assert again[0][1]["ClutchMeas_Counter"] == (first[0][1]["ClutchMeas_Counter"] + 1) % 16
    assert rig.plant.tick_index == tick_before and node.next_tick == 1 and node.trial_rejected == 1


def test_the_ecu_counts_jumps_and_refuses_frames_by_one_counter_state(rig):
    """One alive-counter state machine per received stream: a frame that fails its checks
    (here an E2E-intact command out of the DBC range) is not taken into it, so the next
    frame is judged, and counted, against the last frame that passed."""
    from can_bridge.e2e import e2e_crc

    node = rig.make()
    start(rig, node, ticks=10)
    for counter, tick in ((0, 0), (1, 1)):
        rig.send("TCU_ClutchCmd", ClutchCmd_Current=185.0, ClutchCmd_Tick=tick, ClutchCmd_Counter=counter)
        node.service()
    good = rig.codec.encode("TCU_ClutchCmd", {"ClutchCmd_Current": 185.0, "ClutchCmd_Tick": 2,
                                               "ClutchCmd_Counter": 2})
    packed = int.from_bytes(good.data, "little") | (16000 << 12)  # raw current 1600.0 mA > 1200
    data = bytearray(packed.to_bytes(4, "little"))
    data[0] = e2e_crc(rig.codec.data_id("TCU_ClutchCmd"), bytes(data[1:]))
    good.data = data
    rig.tcu_bus.send(good)
    node.service()
    assert node.counters.dropped_frames["out_of_range"] == 1 and node.counters.counter_jumps == 0
    rig.send("TCU_ClutchCmd", ClutchCmd_Current=185.0, ClutchCmd_Tick=2, ClutchCmd_Counter=3)
    node.service()
    # 1 -> 3: one frame lost as far as the counter knows, accepted (step 2) and counted as a jump
    assert node.next_tick == 3 and node.counters.counter_jumps == 1
    rig.send("TCU_ClutchCmd", ClutchCmd_Current=185.0, ClutchCmd_Tick=3, ClutchCmd_Counter=7)
    node.service()
    assert node.next_tick == 3 and node.counters.dropped_frames["counter_jump"] == 1
    assert node.counters.counter_jumps == 2
