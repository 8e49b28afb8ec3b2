"""A learning run with the TCU firmware as the TCU (SIL or PIL): the firmware
plays, observes and learns by itself; this side runs the unchanged clutch
ECU node (firmware_sim.ecu_node.EcuNode) on the firmware's SLCAN link and
watches the link to write the usual results.

What is watched, per trial attempt (a `start` of the ECU): the current the
plant was driven with at every tick (the ECU's applied command), and the
measurement and bench truth as the ECU sent them, decoded by the DBC codec
exactly as the Python TCU decodes them.  An attempt that reaches the ECU's
`done` is a trial; one that the firmware abandons (a new `start` before
`done`) is recorded as discarded.  The metrics (SPEC §7) are the learning
loop's (`tracking_errors` on the bench torque), so a firmware run and
`learn --kernel q` are compared number for number.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import can
import numpy as np

from can_bridge import Codec
from can_bridge.recorder import RecordingBus
from clutch_ilc.errors import ClutchIlcError
from clutch_ilc.learning.loop import LearningResult, default_snapshots
from clutch_ilc.learning.metrics import tracking_errors

MEAS, BENCH, STATUS, CMD = "ECU_ClutchMeas", "ECU_BenchTruth", "ECU_Status", "TCU_ClutchCmd"


class FirmwareStopped(ClutchIlcError):
    """The firmware process ended, or stopped making progress, before the run was complete."""


@dataclass
class Attempt:
    trial: int
    n: int
    current: list = field(default_factory=list)
    torque_meas: np.ndarray = None
    torque_true: np.ndarray = None
    piston_pos: np.ndarray = None

    def __post_init__(self):
        self.torque_meas = np.full(self.n, np.nan)
        self.torque_true = np.full(self.n, np.nan)
        self.piston_pos = np.full(self.n, np.nan)


class RecordingPlant:
    """The ECU's plant with every reset and step seen by `watch` (the current
    the plant is driven with is the ECU's applied command)."""

    def __init__(self, plant, watch: "LinkWatch"):
        self._plant, self._watch = plant, watch
        self.Ts = plant.Ts

    def reset(self, n, trial=None, **kw):
        self._watch.on_reset(int(trial), int(n))
        return self._plant.reset(n, trial=trial, **kw)

    def step(self, current):
        self._watch.on_step(float(current))
        return self._plant.step(current)

    def __getattr__(self, name):
        return getattr(self._plant, name)


class LinkWatch(can.Listener):
    """Collects trial attempts from the ECU's side of the link."""

    def __init__(self):
        self.codec = Codec()
        self.attempt: Attempt | None = None
        self.completed: list[Attempt] = []
        self.abandoned: list[Attempt] = []
        self._k_meas = self._k_bench = 0

    def on_reset(self, trial: int, n: int) -> None:
        if self.attempt is not None:
            self.abandoned.append(self.attempt)
        self.attempt = Attempt(trial, n)
        self._k_meas = self._k_bench = 0

    def on_step(self, current: float) -> None:
        if self.attempt is not None:
            self.attempt.current.append(current)

    def on_message_received(self, msg) -> None:
        if getattr(msg, "is_rx", True) or self.attempt is None:
            return  # only what the ECU sends
        a = self.attempt
        d = self.codec.decode(msg)
        if d.name == MEAS and self._k_meas < a.n and len(a.current) == self._k_meas + 1:
            a.torque_meas[self._k_meas] = d.signals["ClutchMeas_Torque"]
            self._k_meas += 1
        elif d.name == BENCH and self._k_bench < self._k_meas:
            a.torque_true[self._k_bench] = d.signals["Bench_TorqueTrue"]
            a.piston_pos[self._k_bench] = d.signals["Bench_PistonPos"]
            self._k_bench += 1
        elif d.name == STATUS and d.signals["Status_State"] == "done" and d.signals["Status_Trial"] == a.trial:
            self.completed.append(a)
            self.attempt = None


def learn_with_firmware(fw, ecu_factory, method: str, torque_ref, piston_ref, u0, iterations: int, *,
                        resume: tuple[LearningResult, int] | None = None, on_trial=None, checkpoint=None,
                        stall_s: float = 30.0, kill_at_trial: int | None = None,
                        link=None) -> tuple[LearningResult, dict]:
    """Serve the ECU on the firmware's link until `iterations` trials are done.

    fw : a started firmware.FirmwareProcess.  ecu_factory(bus, plant_wrapper)
        -> EcuNode: builds the unchanged ECU node on the given bus with the
        plant wrapped by `plant_wrapper`.
    resume : (result so far, trials done) of an interrupted run.
    kill_at_trial : tests only: SIGKILL the firmware in the middle of this trial (at tick 100).
    link : tests only: wraps the firmware's bus between the ECU and the wire
        (fault injection); the results are taken on the ECU's side of it.
    Returns (result, info): info has the ECU's counts and the link's speed.
    """
    watch = LinkWatch()
    bus = RecordingBus(fw.bus if link is None else link(fw.bus), watch)
    try:
        return _serve(fw, bus, watch, ecu_factory, method, torque_ref, u0, iterations, resume, on_trial,
                      checkpoint, stall_s, kill_at_trial)
    finally:
        bus._is_shutdown = True   # the link is the firmware process's: FirmwareProcess.stop closes it


def _serve(fw, bus, watch, ecu_factory, method, torque_ref, u0, iterations, resume, on_trial, checkpoint,
           stall_s, kill_at_trial):
    node = ecu_factory(bus, lambda plant: RecordingPlant(plant, watch))
    keep = set(default_snapshots(iterations))
    if resume is not None:
        result, done = resume
    else:
        result = LearningResult(method=method, t=None, u_initial=np.asarray(u0, float).copy(),
                                law={"name": method, "kernel": "q", "tcu": fw.kind}, metrics_from="bench")
        done = 0
    seen_abandoned = 0
    last_progress = time.monotonic()
    t_first = None
    ticks = 0
    node.poll()
    while done < iterations:
        msg = bus.recv(timeout=0.002)
        if msg is not None:
            node.handle(msg)
            last_progress = time.monotonic()
        node.poll()
        if t_first is None and watch.attempt is not None:
            t_first = time.perf_counter()
        while len(watch.abandoned) > seen_abandoned:
            a = watch.abandoned[seen_abandoned]
            seen_abandoned += 1
            if a.trial > done and a.current:   # a start sent twice restarts an attempt with no tick
                result.discarded.append({"trial": a.trial, "reason": "abandoned_by_tcu"})
        while watch.completed:
            a = watch.completed.pop(0)
            if a.trial <= done:   # a trial replayed after a restart: the same input, the same noise
                continue
            if a.trial != done + 1:
                raise FirmwareStopped(f"the firmware played trial {a.trial} after trial {done}: its stored "
                                      f"input belongs to another run (remove its nvm files to start afresh)")
            ticks += a.n
            done = a.trial
            cur = np.asarray(a.current, float)
            if result.t is None:
                result.t = np.arange(a.n) * node.Ts
            rmse, mx = tracking_errors(torque_ref, a.torque_true)
            result.rmse_nm.append(rmse)
            result.max_error_nm.append(mx)
            if done in keep:
                result.trials[done] = {
                    "current_ma": cur, "torque_meas_nm": a.torque_meas.copy(),
                    "torque_true_nm": a.torque_true.copy(), "piston_pos_m": a.piston_pos.copy(),
                    "piston_hat_m": np.full(a.n, np.nan),   # the estimate stays in the firmware
                    "chamber_pressure_pa": np.full(a.n, np.nan), "spool_pos_m": np.full(a.n, np.nan)}
            result.applied = getattr(result, "applied", {})
            result.applied[done] = cur
            result.u_final = cur
            if on_trial is not None:
                on_trial(done, rmse, mx)
            if checkpoint is not None:
                checkpoint(result, done, cur)
        a = watch.attempt
        if kill_at_trial is not None and a is not None and a.trial == kill_at_trial and len(a.current) >= 100:
            fw.kill()   # mid-trial: its first 100 ticks played
        if not fw.alive():
            raise FirmwareStopped(f"the {fw.kind.upper()} firmware ended after trial {done} "
                                  f"(exit status {fw.proc.returncode if fw.proc else '?'})")
        if time.monotonic() - last_progress > stall_s:
            raise FirmwareStopped(f"no frame from the {fw.kind.upper()} firmware for {stall_s:g} s after trial {done}")
    wall = time.perf_counter() - t_first if t_first is not None else float("nan")
    # let the last status go out and the firmware report its counts
    end = time.monotonic() + 0.3
    while time.monotonic() < end:
        msg = bus.recv(timeout=0.01)
        if msg is not None:
            node.handle(msg)
        node.poll()
    info = {"ecu": ecu_counts(node), "ticks": ticks,
            "ticks_per_s": round(ticks / wall, 1) if ticks and wall > 0 else None}
    return result, info


def ecu_counts(node) -> dict:
    c = node.counters
    return {"bad_frames": int(node._sup_cmd.refused + node._sup_ctrl.refused + sum(c.dropped_frames.values())),
            "rejected_cmds": int(c.rejected_cmds), "trials_done": int(c.trials_done),
            "safe_states": int(c.safe_states), "refused_starts": int(c.refused_starts)}
