"""The learning loop over the bus: TCU node + ECU node on python-can's virtual
interface, against the direct loop; real time at 1 kHz."""
from __future__ import annotations

import can
import numpy as np
import pytest

from can_bridge.clock import MonotonicClock
from can_bridge.virtual import FastVirtualBus
from clutch_ilc.config.factory import make_plant
from clutch_ilc.learning.loop import DirectTrials, run_learning_on
from clutch_ilc.learning.methods import METHODS, build_method
from clutch_ilc.tcu.node import BusTimeout, SampleBudget, TcuNode
from clutch_ilc.tcu.session import BusTrials
from tests.conftest import fresh_channel

#: SPEC §8.3: lockstep = the direct loop up to the DBC's quantisation (y 0.05 N m,
#: u 0.1 mA, bench torque 0.01 N m).  Measured over 30 trials of every method:
#: |dMAX| <= 0.04 N m on the converging laws, <= 0.87 % of MAX on the diverging
#: ones (their updates amplify the quantisation); the bound leaves ~2x margin.
ABS_NM, REL = 0.05, 0.02


@pytest.fixture
def rig_factory(node_pair):
    """Both nodes as the CLI runs them in one process (LocalEcu: the ECU in a thread in real time)."""
    def make(observer, realtime=False, bench=True, timeout_ticks=5, budget=SampleBudget()):
        return node_pair(observer, realtime=realtime, local=True,
                         ecu_kw={"send_bench_truth": bench, "cmd_timeout_ticks": timeout_ticks},
                         tcu_kw={"expect_bench_truth": bench, "meas_timeout_ticks": timeout_ticks,
                                 "budget": budget})

    return make


def test_per_tick_observer_equals_the_whole_trial_run(cfg, shared, rig_factory):
    ref, observer = shared
    rig = rig_factory(observer)
    u = build_method(cfg, "proposed", shared=shared).u0
    bt = rig.tcu.run_trial(1, u)
    # the same kernel over the same stored trial, in one call
    np.testing.assert_array_equal(bt.x_hat, observer.run(bt.current, bt.torque_meas))
    assert np.all(np.isfinite(bt.torque_true)) and bt.missing == 0


@pytest.mark.parametrize("method", METHODS)
def test_lockstep_learning_equals_the_direct_loop_up_to_quantisation(cfg, shared, rig_factory, method):
    n = 30
    s = build_method(cfg, method, shared=shared)
    direct = run_learning_on(DirectTrials(make_plant(cfg), s.observer), s.law, s.reference.torque,
                             s.reference.piston_position, s.u0, n)
    rig = rig_factory(shared[1])
    s = build_method(cfg, method, shared=shared)
    bus = run_learning_on(BusTrials(rig.tcu), s.law, s.reference.torque, s.reference.piston_position, s.u0, n)
    for key in ("max_error_nm", "rmse_nm"):
        d, b = np.array(getattr(direct, key)), np.array(getattr(bus, key))
        assert np.all(np.abs(b - d) <= ABS_NM + REL * d), (key, np.abs(b - d).max())
    assert not np.array_equal(bus.max_error_nm, direct.max_error_nm)  # the frames really quantise


@pytest.mark.parametrize("method", ["proposed", "norm-optimal"])
def test_lockstep_learning_with_the_compiled_frame_path_equals_the_python_codec_bit_for_bit(cfg, shared, method):
    # the frame path of issue 16 (compiled codec, FastVirtualBus) against the reference one
    # (the Python codec on python-can's own VirtualBus): every current, measurement and metric equal
    from firmware_sim.ecu_node import EcuNode

    from can_bridge import Codec

    runs = {}
    for path in ("compiled", "python"):
        ch = fresh_channel(f"path-{path}")
        make_bus = FastVirtualBus if path == "compiled" else (lambda **kw: can.Bus(interface="virtual", **kw))
        tcu_bus, ecu_bus = make_bus(channel=ch), make_bus(channel=ch)
        try:
            clock = MonotonicClock()
            ecu = EcuNode(ecu_bus, make_plant(cfg), clock, codec=Codec(compiled=path == "compiled"))
            ecu.poll()
            tcu = TcuNode(tcu_bus, clock, shared[1], Ts=cfg.trial.Ts, pump=ecu.service,
                          codec=Codec(compiled=path == "compiled"))
            tcu.wait_for_ecu(2.0)
            s = build_method(cfg, method, shared=shared)
            stored = []
            runs[path] = run_learning_on(BusTrials(tcu), s.law, s.reference.torque, s.reference.piston_position,
                                         s.u0, 4, diagnose=lambda t, kept=stored: kept.append(t) or {})
            runs[path].stored = stored
        finally:
            tcu_bus.shutdown()
            ecu_bus.shutdown()
    a, b = runs["compiled"], runs["python"]
    for key in ("max_error_nm", "rmse_nm"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
    assert len(a.stored) == len(b.stored) == 4
    for ta, tb in zip(a.stored, b.stored):
        for key in ("current", "torque_meas", "x_hat"):
            np.testing.assert_array_equal(getattr(ta, key), getattr(tb, key))


def test_realtime_ten_trials_at_1khz_report_jitter(cfg, shared, rig_factory):
    # timeouts of 50 ticks and no sample budget, not the shipped 5 and 4: two nodes sharing one
    # interpreter on a loaded machine stall for milliseconds; the 5-tick reaction and the budget are
    # tested on a manual clock (test_ecu_node.py) and in lockstep (test_bus_faults.py)
    rig = rig_factory(shared[1], realtime=True, timeout_ticks=50, budget=SampleBudget(max_share=1.0))
    s = build_method(cfg, "proposed", shared=shared)
    source = BusTrials(rig.tcu)
    res = run_learning_on(source, s.law, s.reference.torque, s.reference.piston_position, s.u0, 10)
    timing = source.timing()
    assert res.iterations == 10 and timing["trials"] == 10
    j = timing["period_jitter_ms"]
    assert 0.0 <= j["median"] <= j["p99"] <= j["max"]
    assert timing["missing_samples"] == 0  # the virtual bus loses nothing, late or not
    # what the TCU reports is the ECU's own count (a loaded machine makes misses, not lies)
    # (Status_DeadlineMisses saturates at 255 per trial; discarded trials are not in the TCU's report)
    per_trial = rig.ecu.counters.misses_per_trial
    if not res.discarded:
        assert timing["deadline_misses"] == sum(min(m, 255) for m in per_trial)
    assert j["median"] < 0.5  # the typical tick keeps its period (max and p99 depend on the machine)


def test_hil_mode_without_bench_truth(cfg, shared, rig_factory):
    rig = rig_factory(shared[1], bench=False)
    s = build_method(cfg, "proposed", shared=shared)
    bt = rig.tcu.run_trial(1, s.u0)
    assert np.all(np.isnan(bt.torque_true)) and np.all(np.isfinite(bt.torque_meas))
    res = run_learning_on(BusTrials(rig.tcu), s.law, s.reference.torque, s.reference.piston_position, s.u0,
                          2, metrics_from="measured")
    assert res.metrics_from == "measured" and np.all(np.isfinite(res.max_error_nm))


def test_tcu_gives_up_without_an_answer_in_one_line(shared):
    bus = FastVirtualBus(channel=fresh_channel("silent"))
    try:
        tcu = TcuNode(bus, MonotonicClock(), shared[1], Ts=1e-3, answer_timeout_s=0.2)
        with pytest.raises(BusTimeout, match=r"no ECU_Status .* within 0.2 s"):
            tcu.wait_for_ecu(0.2)
        with pytest.raises(BusTimeout, match="start of trial 1"):
            tcu.run_trial(1, np.zeros(10))
    finally:
        bus.shutdown()


def test_fast_virtual_bus_interoperates_with_python_cans_virtual_bus():
    ch = fresh_channel("interop")
    fast, plain = FastVirtualBus(channel=ch), can.Bus(interface="virtual", channel=ch)
    try:
        msg = can.Message(arbitration_id=0x123, data=b"\x01\x02\x03", is_extended_id=False)
        fast.send(msg)
        got = plain.recv(timeout=1.0)
        assert (got.arbitration_id, bytes(got.data), got.dlc, got.is_rx) == (0x123, b"\x01\x02\x03", 3, True)
        msg.data[0] = 0xFF  # the receiver got a copy, not the sender's buffer
        assert got.data[0] == 0x01
        plain.send(can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False))
        assert fast.recv(timeout=1.0).arbitration_id == 0x7FF
    finally:
        fast.shutdown()
        plain.shutdown()


def test_fast_virtual_bus_delivers_the_frame_python_cans_virtual_bus_delivers():
    # the same frames through both buses: every field a receiver sees is equal
    # (python-can's own deepcopy is the reference), remote and error frames included
    frames = [
        can.Message(arbitration_id=0x101, data=b"\x10\x20\x30\x40\x50", is_extended_id=False),
        can.Message(arbitration_id=0x1ABCDEF, data=bytes(8), is_extended_id=True),
        can.Message(arbitration_id=0x110, is_remote_frame=True, dlc=5, is_extended_id=False),
        can.Message(is_error_frame=True, arbitration_id=0, dlc=0),
        can.Message(arbitration_id=0x120, data=bytes(range(12)), is_fd=True, bitrate_switch=True,
                    error_state_indicator=True, is_extended_id=False, timestamp=12.5),
    ]
    fields = ("arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame", "dlc", "is_fd", "is_rx", "bitrate_switch", "error_state_indicator")
    got = {}
    for kind in ("fast", "plain"):
        ch = fresh_channel(f"fields-{kind}")
        make = FastVirtualBus if kind == "fast" else (lambda **kw: can.Bus(interface="virtual", **kw))
        tx, rx = make(channel=ch, preserve_timestamps=True), make(channel=ch)
        try:
            for m in frames:
                tx.send(m)
            got[kind] = [rx.recv(timeout=1.0) for _ in frames]
            assert all(m.channel == ch for m in got[kind])
            assert rx.recv(timeout=0.0) is None
        finally:
            tx.shutdown()
            rx.shutdown()
    for fast, plain in zip(got["fast"], got["plain"]):
        assert type(fast) is can.Message
        assert [getattr(fast, f) for f in fields] == [getattr(plain, f) for f in fields]
        assert (bytes(fast.data), fast.timestamp) == (bytes(plain.data), plain.timestamp)
        assert isinstance(fast.data, bytearray)


def test_fast_virtual_bus_honours_filters_and_a_closed_bus():
    ch = fresh_channel("filters")
    tx, rx = FastVirtualBus(channel=ch), FastVirtualBus(channel=ch, can_filters=[
        {"can_id": 0x110, "can_mask": 0x7FF, "extended": False}])
    try:
        for i in (0x101, 0x110, 0x120, 0x110):
            tx.send(can.Message(arbitration_id=i, data=b"", is_extended_id=False))
        assert [rx.recv(timeout=0.2).arbitration_id for _ in range(2)] == [0x110, 0x110]
        assert rx.recv(timeout=0.0) is None
    finally:
        tx.shutdown()
        rx.shutdown()
    with pytest.raises(can.CanOperationError):
        rx.recv(timeout=0.0)
    with pytest.raises(can.CanOperationError):
        tx.send(can.Message(arbitration_id=0x101, data=b"", is_extended_id=False))


def test_a_local_realtime_ecu_shortens_the_gils_switch_interval_while_it_serves(node_pair):
    import sys

    from clutch_ilc.tcu.session import REALTIME_SWITCH_INTERVAL_S

    before = sys.getswitchinterval()
    pair = node_pair(realtime=True, local=True)
    assert REALTIME_SWITCH_INTERVAL_S < before
    assert sys.getswitchinterval() == pytest.approx(REALTIME_SWITCH_INTERVAL_S)
    pair.local.stop()
    assert sys.getswitchinterval() == pytest.approx(before)
