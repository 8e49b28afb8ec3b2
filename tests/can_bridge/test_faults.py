"""Fault injection (can_bridge.faults): the `--inject` text, each
fault alone frame by frame on a test-owned clock, replayed draw by draw from
the documented streams, and a lockstep trial through faults that either
completes or ends in a BusError, never another exception and never a hang."""
from __future__ import annotations

import itertools
import threading
import time

import can
import numpy as np
import pytest

from can_bridge import CanBridgeError, Codec
from can_bridge.clock import ManualClock, MonotonicClock
from can_bridge.errors import FaultSpecError
from can_bridge.faults import FAULTS, FaultSpec, FaultyBus, corrupted
from can_bridge.virtual import FastVirtualBus
from clutch_ilc.commands import _bus
from clutch_ilc.errors import ConfigError

_channels = itertools.count()
EXAMPLE = "drop=0.01,corrupt=0.001,delay_ms=2,duplicate=0.001,reorder=0.001,seed=7"


# ---- the spec --------------------------------------------------------------
def test_parse_accepts_the_issue_example_and_prints_it_back():
    spec = FaultSpec.parse(EXAMPLE)
    assert (spec.drop, spec.corrupt, spec.delay_ms, spec.duplicate, spec.reorder, spec.seed) == \
        (0.01, 0.001, 2.0, 0.001, 0.001, 7)
    assert (spec.delay, spec.reorder_ms, spec.direction) == (1.0, 1.0, "both")  # the defaults
    assert spec.active and FaultSpec.parse(str(spec)) == spec
    assert FaultSpec.parse(" seed = 3 , direction = rx ") == FaultSpec(seed=3, direction="rx")
    assert not FaultSpec.parse("seed=3").active


@pytest.mark.parametrize("text, says", [
    ("", "empty fault spec"),
    ("   ", "empty fault spec"),
    ("drop", "'drop': expected KEY=VALUE"),
    ("drop=", "'drop=': expected KEY=VALUE"),
    ("drop=0.1,,seed=1", "'': expected KEY=VALUE"),
    ("dorp=0.1", "'dorp': unknown key"),
    ("drop=lots", "drop=lots: not a number"),
    ("drop=nan", "drop=nan: not a finite number"),
    ("delay_ms=inf", "delay_ms=inf: not a finite number"),
    ("drop=1.5", "drop=1.5: a probability must be a number in 0..1"),
    ("corrupt=-0.1", "corrupt=-0.1: a probability must be a number in 0..1"),
    ("delay_ms=-2", "delay_ms=-2: a time must be a finite number of ms >= 0"),
    ("seed=1.5", "seed=1.5: not an integer"),
    ("seed=-1", "seed=-1: must be an integer >= 0"),
    ("direction=up", "direction=up: must be tx, rx or both"),
    ("drop=0.1,drop=0.2", "'drop': given twice"),
])
def test_a_malformed_spec_is_one_line_with_the_accepted_form(text, says):
    with pytest.raises(FaultSpecError) as err:
        FaultSpec.parse(text)
    line = str(err.value)
    assert isinstance(err.value, CanBridgeError) and isinstance(err.value, ValueError)
    assert "\n" not in line and line.startswith(says), line
    assert "accepted: KEY=VALUE" in line and EXAMPLE in line


def test_the_dataclass_checks_its_values_too():
    with pytest.raises(FaultSpecError, match="drop=2"):
        FaultSpec(drop=2)
    with pytest.raises(FaultSpecError, match="seed=True"):
        FaultSpec(seed=True)


def test_the_cli_refuses_a_malformed_inject_in_one_line_before_opening_a_bus():
    with pytest.raises(ConfigError) as err:
        _bus.open_bus({"interface": "no-such-interface"}, inject="drop=2")
    assert str(err.value).startswith("--inject drop=2: a probability") and "\n" not in str(err.value)


def test_clutch_ilc_ecu_refuses_a_malformed_inject_in_one_line(capsys):
    from clutch_ilc.cli import main

    assert main(["ecu", "--inject", "drop=0.01,delay_ms=-1"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("clutch-ilc ecu: error: --inject delay_ms=-1: a time"), err


def test_the_cli_wraps_the_bus_only_for_an_active_spec():
    ch = f"faults-cli-{next(_channels)}"
    plain = _bus.open_bus({"interface": "virtual", "channel": ch}, inject="seed=4")
    faulty = _bus.open_bus({"interface": "virtual", "channel": ch}, inject=EXAMPLE)
    try:
        assert not isinstance(plain, FaultyBus)
        assert isinstance(faulty, FaultyBus) and faulty.spec == FaultSpec.parse(EXAMPLE)
        assert "faults drop=0.01" in faulty.channel_info
    finally:
        plain.shutdown()
        faulty.shutdown()
    assert faulty._bus._is_shutdown  # shutdown() forwards


# ---- each fault alone, frame by frame ----------------------------------------
class Pair:
    """A node's bus wrapped in a FaultyBus, and the peer at the other end of the wire."""

    def __init__(self, spec, clock=None):
        ch = f"faults-{next(_channels)}"
        self.clock = clock if clock is not None else ManualClock()
        self.inner, self.peer = FastVirtualBus(channel=ch), FastVirtualBus(channel=ch)
        self.bus = FaultyBus(self.inner, FaultSpec.parse(spec) if isinstance(spec, str) else spec, self.clock)

    def wire(self) -> list:
        """Every frame that reached the peer so far."""
        out = []
        while (m := self.peer.recv(timeout=0.0)) is not None:
            out.append(m)
        return out

    def received(self) -> list:
        """Every frame the node gets now (recv with no wait)."""
        out = []
        while (m := self.bus.recv(timeout=0.0)) is not None:
            out.append(m)
        return out

    def close(self):
        self.bus.shutdown()
        self.peer.shutdown()


@pytest.fixture
def pair():
    made = []

    def make(spec, clock=None):
        made.append(Pair(spec, clock))
        return made[-1]

    yield make
    for p in made:
        p.close()


def frames(n, dlc=4):
    """Frames 0..n-1, told apart by their first two payload bytes."""
    return [can.Message(arbitration_id=0x110, is_extended_id=False,
                        data=i.to_bytes(2, "little") + bytes(dlc - 2)) for i in range(n)]


def index(msg) -> int:
    return int.from_bytes(msg.data[:2], "little")


def draws(seed, direction, n):
    """The module docstring's stream: six uniforms per frame from default_rng([seed, 0 tx | 1 rx])."""
    return np.random.default_rng([seed, {"tx": 0, "rx": 1}[direction]]).random((n, 6))


def through(p, direction, msgs):
    """Pass `msgs` through the injector in `direction`; what came out, now."""
    if direction == "tx":
        for m in msgs:
            p.bus.send(m)
        return p.wire()
    for m in msgs:
        p.peer.send(m)
    return p.received()


def released(p, direction):
    """What the injector lets out on the next call into it (a recv with no wait)."""
    if direction == "tx":
        assert p.bus.recv(timeout=0.0) is None
        return p.wire()
    return p.received()


@pytest.mark.parametrize("direction", ["tx", "rx"])
def test_drop_discards_exactly_the_frames_its_draw_picks(pair, direction):
    p = pair("drop=0.3,seed=11")
    out = through(p, direction, frames(300))
    u = draws(11, direction, 300)
    assert [index(m) for m in out] == [i for i in range(300) if u[i, 0] >= 0.3]
    assert p.bus.counts == {"drop": int((u[:, 0] < 0.3).sum()), "corrupt": 0, "duplicate": 0, "delay": 0,
                            "reorder": 0}
    other = "rx" if direction == "tx" else "tx"
    assert p.bus.direction_counts[direction]["frames"] == 300 and p.bus.direction_counts[other]["frames"] == 0


@pytest.mark.parametrize("direction", ["tx", "rx"])
def test_corrupt_flips_the_one_payload_bit_its_draw_picks(pair, direction):
    sent = frames(200, dlc=7)
    p = pair("corrupt=0.25,seed=5")
    out = through(p, direction, sent)
    u = draws(5, direction, 200)
    assert len(out) == 200 and p.bus.counts["corrupt"] == int((u[:, 1] < 0.25).sum()) > 0
    for i, (before, after) in enumerate(zip(sent, out)):
        flipped = int.from_bytes(before.data, "little") ^ int.from_bytes(after.data, "little")
        if u[i, 1] < 0.25:
            assert flipped == 1 << int(u[i, 5] * 56)  # the DBC's bit numbering: byte b // 8, bit b % 8
        else:
            assert flipped == 0
        assert after.arbitration_id == before.arbitration_id
    assert [index(m) for m in sent] == list(range(200))  # the node's own frames are not modified


def test_corrupt_flips_an_id_bit_of_a_frame_without_payload():
    empty = can.Message(arbitration_id=0x120, is_extended_id=False, dlc=0, data=b"")
    remote = can.Message(arbitration_id=0x1ABCDE, is_extended_id=True, is_remote_frame=True, dlc=4)
    assert corrupted(empty, 0.99).arbitration_id == 0x120 ^ (1 << 10)
    assert corrupted(empty, 0.0).arbitration_id == 0x121
    assert corrupted(remote, 0.5).arbitration_id == 0x1ABCDE ^ (1 << 14)
    assert corrupted(remote, 0.5).is_remote_frame and corrupted(remote, 0.5).dlc == 4


@pytest.mark.parametrize("direction", ["tx", "rx"])
def test_duplicate_delivers_the_picked_frames_twice_back_to_back(pair, direction):
    p = pair("duplicate=0.2,seed=3")
    out = through(p, direction, frames(200))
    u = draws(3, direction, 200)
    assert [index(m) for m in out] == [j for i in range(200) for j in ([i, i] if u[i, 2] < 0.2 else [i])]
    assert p.bus.counts["duplicate"] == int((u[:, 2] < 0.2).sum())


@pytest.mark.parametrize("direction", ["tx", "rx"])
def test_delay_holds_every_frame_on_the_injected_clock_and_keeps_the_order(pair, direction):
    p = pair("delay_ms=2,seed=1")
    assert through(p, direction, frames(5)) == []
    p.clock.advance(0.0015)
    assert released(p, direction) == []
    p.clock.advance(0.0005)  # t = 2 ms: due, released on the next call
    out = released(p, direction)
    assert [index(m) for m in out] == [0, 1, 2, 3, 4] and p.bus.counts["delay"] == 5


def test_a_delayed_frame_is_overtaken_by_frames_not_delayed(pair):
    p = pair("delay=0.5,delay_ms=1,seed=9")
    out = through(p, "tx", frames(40))
    u = draws(9, "tx", 40)
    late = [i for i in range(40) if u[i, 4] < 0.5]
    assert [index(m) for m in out] == [i for i in range(40) if i not in late]
    p.clock.advance(0.001)
    p.bus.recv(timeout=0.0)
    assert [index(m) for m in p.wire()] == late


def test_recv_with_a_timeout_returns_a_held_frame_when_it_falls_due(pair):
    p = pair("delay_ms=40", clock=MonotonicClock())
    p.peer.send(frames(1)[0])
    t0 = time.perf_counter()
    got = p.bus.recv(timeout=2.0)
    waited = time.perf_counter() - t0
    assert got is not None and index(got) == 0
    assert 0.04 <= waited < 1.0, waited
    p.bus.send(frames(1)[0])  # a held tx frame goes out while the node waits on recv
    assert p.bus.recv(timeout=0.1) is None
    assert [index(m) for m in p.wire()] == [0]


@pytest.mark.parametrize("direction", ["tx", "rx"])
def test_reorder_swaps_a_frame_with_the_next_one(pair, direction):
    p = pair("reorder=1")
    out = through(p, direction, frames(7))
    # every frame is drawn; one is held back at a time, so frames swap in pairs
    assert [index(m) for m in out] == [1, 0, 3, 2, 5, 4]
    assert p.bus.counts["reorder"] == 4
    p.clock.advance(0.001)  # nothing followed frame 6 within reorder_ms: it goes out alone, late
    assert [index(m) for m in released(p, direction)] == [6]


def test_reorder_with_a_probability_swaps_the_picked_frames(pair):
    p = pair("reorder=0.2,seed=21")
    out = [index(m) for m in through(p, "rx", frames(100))]
    u = draws(21, "rx", 100)
    expect, held = [], None
    for i in range(100):
        if u[i, 3] < 0.2 and held is None:
            held = i
            continue
        expect.append(i)
        if held is not None:
            expect.append(held)
            held = None
    assert out == expect and sorted(out + ([held] if held is not None else [])) == list(range(100))


def test_direction_limits_the_faults_to_one_side(pair):
    p = pair("drop=1,direction=rx")
    assert [index(m) for m in through(p, "tx", frames(3))] == [0, 1, 2]
    assert through(p, "rx", frames(3)) == []
    assert p.bus.direction_counts["tx"] == {"frames": 3, **{f: 0 for f in FAULTS}}
    assert p.bus.direction_counts["rx"]["drop"] == 3


def test_shutdown_sends_the_held_tx_frames_and_forwards(pair):
    p = pair("delay_ms=50")
    p.bus.send(frames(1)[0])
    assert p.wire() == []
    p.bus.shutdown()
    assert [index(m) for m in p.wire()] == [0] and p.inner._is_shutdown


def _run(spec, seed_frames=400):
    """Mixed faults both ways on a fixed frame sequence: what came out, and the counts."""
    p = Pair(spec)
    try:
        seen = []
        for i, m in enumerate(frames(seed_frames)):
            p.bus.send(m)
            p.peer.send(m)
            if i % 7 == 0:
                p.clock.advance(0.001)
            seen += [("tx", index(f), bytes(f.data)) for f in p.wire()]
            seen += [("rx", index(f), bytes(f.data)) for f in p.received()]
        return seen, p.bus.counts
    finally:
        p.close()


def test_the_same_seed_gives_the_same_faults_and_another_seed_others():
    mixed = "drop=0.05,corrupt=0.05,duplicate=0.05,reorder=0.05,delay=0.3,delay_ms=1.5,seed={}"
    first, again, other = _run(mixed.format(7)), _run(mixed.format(7)), _run(mixed.format(8))
    assert first == again
    assert first[0] != other[0]
    assert all(first[1][f] > 0 for f in FAULTS), first[1]


def test_a_larger_probability_adds_faults_and_moves_no_other():
    # u < P is monotonic in P and every frame draws six numbers, whatever happens to it
    low, high = _run("drop=0.02,corrupt=0.05,seed=2"), _run("drop=0.2,corrupt=0.05,seed=2")
    assert set(x[1] for x in high[0]) < set(x[1] for x in low[0])
    assert {x for x in high[0]} <= {x for x in low[0]}


# ---- a lockstep trial through faults ---------------------------------------
def ecu_measurements(listener) -> dict:
    """{tick k: torque} of every ECU_ClutchMeas on the wire (a resent answer repeats
    its tick; the ECU sends ticks in order, so k mod 32 unwraps)."""
    codec, meas, k, last = Codec(), {}, -1, None
    while (m := listener.recv(timeout=0.0)) is not None:
        d = codec.decode(m)
        if d.name == "ECU_ClutchMeas":
            tick = d.signals["ClutchMeas_Tick"]
            if tick != last:
                k, last = k + 1, tick
            meas[k] = d.signals["ClutchMeas_Torque"]
    return meas


class RecordingObserver:
    """Stands in for the observer: records what the TCU steps it with."""

    x_hat0 = np.zeros(2)

    def __init__(self):
        self.steps = []

    def reset(self, x_hat0=None):
        self.steps = []

    def step(self, u, y):
        self.steps.append((float(u), float(y)))
        return np.zeros(2)


def _lockstep_trial(spec, n_ticks=60, trial=1):
    """One lockstep trial, ECU + TCU on a manual clock, faults on the TCU's bus.
    Returns ("done", BusTrial, ecu_meas) or ("bus_error", exception, ecu_meas)."""
    from clutch_ilc.config.loader import load_config
    from clutch_ilc.config.factory import make_plant
    from clutch_ilc.tcu.node import BusError, TcuNode
    from firmware_sim.ecu_node import EcuNode

    ch = f"faults-trial-{next(_channels)}"
    clock = ManualClock()
    tcu_bus, ecu_bus, listener = (FastVirtualBus(channel=ch) for _ in range(3))
    bus = FaultyBus(tcu_bus, FaultSpec.parse(spec), clock)
    ecu = EcuNode(ecu_bus, make_plant(load_config(None)), clock)
    tcu = TcuNode(bus, clock, RecordingObserver(), Ts=1e-3, answer_timeout_s=0.2, pump=ecu.service)
    u = np.linspace(150.0, 450.0, n_ticks)
    try:
        ecu.poll()
        try:
            tcu.wait_for_ecu(0.5)
            outcome = ("done", tcu.run_trial(trial, u))
        except BusError as exc:
            outcome = ("bus_error", exc)
        return outcome + (ecu_measurements(listener), tcu.observer.steps, u)
    finally:
        bus.shutdown()
        ecu_bus.shutdown()
        listener.shutdown()


SPECS = [
    "drop=0.01,seed={}", "corrupt=0.02,seed={}", "duplicate=0.05,seed={}", "reorder=0.02,seed={}",
    "delay=0.05,delay_ms=3,seed={}", "delay_ms=2,seed={}", EXAMPLE.replace("seed=7", "seed={}"),
    "drop=0.02,corrupt=0.02,duplicate=0.02,reorder=0.02,delay=0.1,delay_ms=5,seed={}",
    "corrupt=0.5,seed={}",  # a bus this bad ends trials: the BusError side
]


@pytest.mark.parametrize("spec", SPECS)
def test_a_lockstep_trial_through_faults_completes_or_raises_a_bus_error(spec):
    outcomes = []
    for seed in range(3):
        result = {}

        def trial():
            try:
                result["r"] = _lockstep_trial(spec.format(seed))
            except BaseException as exc:  # reported below, with its type
                result["exc"] = exc

        worker = threading.Thread(target=trial, daemon=True)
        worker.start()
        worker.join(timeout=60.0)
        assert not worker.is_alive(), f"{spec.format(seed)}: the trial hangs"
        assert "exc" not in result, f"{spec.format(seed)}: {result.get('exc')!r} escaped, not a BusError"
        kind, value, meas, steps, u = result["r"]
        outcomes.append(kind)
        if kind == "done":
            # what reached the controller is what the ECU sent for that tick, or a bridged sample
            assert len(steps) == len(u)
            for k, (uk, yk) in enumerate(steps):
                assert uk == u[k] and np.isfinite(yk) and -819.2 <= yk <= 819.15
                if np.isfinite(value.arrival_s[k]):
                    assert yk == meas[k], (k, yk, meas.get(k))
    assert outcomes  # the kinds seen are in the report of a failing run


@pytest.mark.parametrize("spec", [EXAMPLE, "drop=0.01,duplicate=0.01,reorder=0.01,seed=3"])
def test_a_real_time_trial_through_faults_completes_or_raises_a_bus_error(spec):
    from clutch_ilc.tcu.session import LocalEcu
    from clutch_ilc.config.loader import load_config
    from clutch_ilc.config.factory import make_plant
    from clutch_ilc.tcu.node import BusError, TcuNode
    from firmware_sim.ecu_node import EcuNode

    ch = f"faults-rt-{next(_channels)}"
    clock = MonotonicClock()
    tcu_bus, ecu_bus, listener = (FastVirtualBus(channel=ch) for _ in range(3))
    bus = FaultyBus(tcu_bus, spec, clock)
    ecu = LocalEcu(EcuNode(ecu_bus, make_plant(load_config(None)), clock, realtime=True)).start()
    tcu = TcuNode(bus, clock, RecordingObserver(), Ts=1e-3, realtime=True, answer_timeout_s=0.2)
    u = np.linspace(150.0, 450.0, 200)
    try:
        t0 = time.perf_counter()
        try:
            tcu.wait_for_ecu(1.0)
            trial = tcu.run_trial(1, u)
        except BusError:
            trial = None
        assert time.perf_counter() - t0 < 10.0
        meas, steps = ecu_measurements(listener), tcu.observer.steps
        assert ecu.error is None
        if trial is not None:
            assert [s[0] for s in steps] == list(u)
            for k, (_, yk) in enumerate(steps):
                assert np.isfinite(yk) and -819.2 <= yk <= 819.15
                if np.isfinite(trial.arrival_s[k]):
                    assert yk == meas[k], (k, yk, meas.get(k))
    finally:
        ecu.stop()
        bus.shutdown()
        ecu_bus.shutdown()
        listener.shutdown()
