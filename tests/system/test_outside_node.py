"""Interoperability: nodes written from dbc/clutch.dbc and SPEC §8 alone.

The outside TCU (`tests.outside_node.OutsideNode`) and `OutsideEcu` use only
cantools, python-can and the DBC (and a bitwise CRC-8/AUTOSAR written from
SPEC §8.2), nothing of can_bridge: they are what somebody else's node would be.
Our ECU serves the outside TCU, and our TCU drives the outside ECU."""
from __future__ import annotations

import threading

import can
import numpy as np
import pytest

from tests.outside_node import OutsideNode


@pytest.fixture
def buses():
    ch = f"outside-{id(object())}"
    ours, theirs = can.Bus(interface="virtual", channel=ch), can.Bus(interface="virtual", channel=ch)
    yield ours, theirs
    ours.shutdown()
    theirs.shutdown()


def test_an_outside_tcu_drives_our_ecu(buses):
    from can_bridge.clock import MonotonicClock
    from clutch_ilc.config.loader import load_config
    from clutch_ilc.config.factory import make_plant
    from firmware_sim.ecu_node import EcuNode

    ours, theirs = buses
    cfg = load_config(None)
    ecu = EcuNode(ours, make_plant(cfg), MonotonicClock())
    stop = threading.Event()
    server = threading.Thread(target=ecu.serve, args=(stop,), daemon=True)
    server.start()
    tcu = OutsideNode(theirs)
    n, trial = 120, 4
    u = np.linspace(100.0, 400.0, n)
    try:
        tcu.send("TCU_TrialCtrl", TrialCtrl_Request="start", TrialCtrl_Trial=trial, TrialCtrl_Ticks=n)
        while True:
            name, v = tcu.recv()
            assert name is not None, "no answer to start"
            if name == "ECU_Status" and str(v["Status_State"]) == "running" and v["Status_Trial"] == trial:
                break
        meas, true = [], []
        for k in range(n):
            tcu.send("TCU_ClutchCmd", ClutchCmd_Current=float(u[k]), ClutchCmd_Tick=k)
            got = {}
            while len(got) < 2:
                name, v = tcu.recv()
                assert name is not None, f"no answer at tick {k}"
                if name == "ECU_ClutchMeas":
                    assert v["ClutchMeas_Tick"] == k % tcu.tick_modulus(name) and "ECU_BenchTruth" not in got
                    got[name] = v["ClutchMeas_Torque"]
                elif name == "ECU_BenchTruth":
                    assert "ECU_ClutchMeas" in got  # bench truth right after the measurement
                    got[name] = v["Bench_TorqueTrue"]
            meas.append(got["ECU_ClutchMeas"])
            true.append(got["ECU_BenchTruth"])
        while True:
            name, v = tcu.recv()
            assert name is not None, "no done"
            if name == "ECU_Status" and str(v["Status_State"]) == "done":
                assert v["Status_Trial"] == trial
                break
    finally:
        stop.set()
        server.join(2.0)
    assert tcu.errors == []
    plant = make_plant(cfg)
    plant.reset(n, trial=trial)
    rec = plant.run_trial(np.round(u, 1))
    np.testing.assert_allclose(meas, rec.torque_meas, atol=0.0251)
    np.testing.assert_allclose(true, rec.torque_true, atol=0.0051)


class OutsideEcu(OutsideNode):
    """A toy clutch: torque = 0.1 N m per mA, measured as it is; serves in lockstep."""

    def __init__(self, bus):
        super().__init__(bus)
        self.currents = []
        self.state, self.trial, self.n, self.k = "idle", 0, 0, 0

    def status(self):
        self.send("ECU_Status", Status_State=self.state, Status_Trial=self.trial, Status_Fault="none",
                  Status_DeadlineMisses=0, Status_RejectedCmds=0)

    def serve(self, stop):
        self.status()
        while not stop.is_set():
            name, v = self.recv(timeout=0.05)
            if name == "TCU_TrialCtrl" and str(v["TrialCtrl_Request"]) == "start":
                self.state, self.trial, self.n, self.k = "running", v["TrialCtrl_Trial"], v["TrialCtrl_Ticks"], 0
                self.status()
            elif name == "TCU_ClutchCmd" and self.state == "running" and v["ClutchCmd_Tick"] == self.k % self.tick_modulus(name):
                self.currents.append(v["ClutchCmd_Current"])
                self.send("ECU_ClutchMeas", ClutchMeas_Torque=0.1 * v["ClutchCmd_Current"], ClutchMeas_Tick=self.k)
                self.send("ECU_BenchTruth", Bench_TorqueTrue=0.1 * v["ClutchCmd_Current"],
                          Bench_PistonPos=1e-3, Bench_Tick=self.k)
                self.k += 1
                if self.k == self.n:
                    self.state = "done"
                    self.status()


def test_our_tcu_drives_an_outside_ecu(buses):
    from can_bridge.clock import MonotonicClock
    from clutch_ilc.config.loader import load_config
    from clutch_ilc.learning.methods import shared_setup
    from clutch_ilc.tcu.node import TcuNode

    ours, theirs = buses
    ecu = OutsideEcu(theirs)
    stop = threading.Event()
    server = threading.Thread(target=ecu.serve, args=(stop,), daemon=True)
    server.start()
    cfg = load_config(None)
    observer = shared_setup(cfg)[1]
    tcu = TcuNode(ours, MonotonicClock(), observer, Ts=cfg.trial.Ts)
    u = np.linspace(0.0, 1200.0, 150)
    try:
        tcu.wait_for_ecu(2.0)
        bt = tcu.run_trial(1, u)
    finally:
        stop.set()
        server.join(2.0)
    assert ecu.errors == []
    np.testing.assert_allclose(ecu.currents, u, atol=0.05 + 1e-9)        # 0.1 mA resolution
    np.testing.assert_allclose(bt.torque_meas, 0.1 * u, atol=0.025 + 1e-9)
    np.testing.assert_allclose(bt.piston_pos, 1e-3, atol=0.25e-6 + 1e-12)
    np.testing.assert_array_equal(bt.x_hat, observer.run(u, bt.torque_meas))
