"""The TCU on the bus (SPEC §8.3): plays one trial's current profile to the
clutch ECU, steps the observer on every `ECU_ClutchMeas`, and hands the stored
trial to the learning loop.

The node takes an injected `can.BusABC`, a clock (`now()`, `sleep_until()`) and
the observer; it never opens a bus.  In lockstep it sends the command of tick
k+1 only after it has the measurement of tick k and, where the ECU sends it,
its bench truth, and gives up after `answer_timeout_s` without an expected
answer.  In real time it sends the command of tick k+1 as soon as the
measurement of tick k is in, and records when each measurement arrived, so a
run reports its tick-period jitter.

`pump`, when given, is called before every wait on the bus: the in-process
ECU's `service()` in a single-threaded lockstep run (deterministic, and twice
as fast as two threads handing frames over).

The observer runs one tick per measurement (`Observer.step`, the kernel a TCU
runs); row k of the stored estimate is the a-priori estimate at t_k, the same
convention as `Observer.run`.  The bench truth (`ECU_BenchTruth`) is stored
for the metrics only; nothing of it reaches the observer or the law.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from can_bridge import Codec
from ilc_core.errors import ClutchIlcError

log = logging.getLogger(__name__)

CMD, MEAS, BENCH, CTRL, STATUS = ("TCU_ClutchCmd", "ECU_ClutchMeas", "ECU_BenchTruth",
                                  "TCU_TrialCtrl", "ECU_Status")
#: how long a lockstep TCU waits for an expected answer before giving up (SPEC §8.3)
ANSWER_TIMEOUT_S = 2.0


class BusError(ClutchIlcError):
    """The bus or the node on the other end did not do what SPEC §8 says."""


class BusTimeout(BusError, TimeoutError):
    """No expected answer in time."""


@dataclass
class BusTrial:
    """One trial as the TCU saw it; arrays shape (N,) unless stated.

    t [s]; current [mA] (commanded); torque_meas [N m] (`ECU_ClutchMeas`);
    x_hat (N, 2) [m] (a-priori observer estimate at each tick); bench truth
    torque_true [N m] and piston_pos [m] (NaN where the ECU sends none);
    chamber_pressure, spool_pos: NaN (not on the bus); arrival_s [s] clock
    time at which each measurement was handled (NaN if it never came);
    missing: measurements that never came (real time: bridged by holding the
    last one); ecu_deadline_misses, ecu_rejected_cmds: the ECU's counts of the
    trial from its last `ECU_Status` (None if it sent none after the trial).
    """

    t: np.ndarray
    current: np.ndarray
    torque_meas: np.ndarray
    x_hat: np.ndarray
    torque_true: np.ndarray
    piston_pos: np.ndarray
    chamber_pressure: np.ndarray
    spool_pos: np.ndarray
    arrival_s: np.ndarray
    missing: int = 0
    ecu_deadline_misses: int | None = None
    ecu_rejected_cmds: int | None = None
    has_bench_truth: bool = True
    dropped_frames: dict = field(default_factory=dict)


class TcuNode:
    """The TCU's bus side.

    Parameters
    ----------
    bus : can.BusABC.  clock : `now()` [s], `sleep_until(t)`.
    observer : ilc_core.observer.Observer (any kernel); reset at each trial start.
    Ts : tick [s] (the observer's).
    realtime : False = lockstep, True = the ECU's 1 kHz pace.
    expect_bench_truth : wait for `ECU_BenchTruth` after each measurement
        (a simulated ECU sends it; a HIL bench ECU does not).
    """

    def __init__(self, bus, clock, observer, *, Ts: float, codec: Codec | None = None,
                 realtime: bool = False, expect_bench_truth: bool = True,
                 answer_timeout_s: float = ANSWER_TIMEOUT_S, pump=None):
        self.bus, self.clock, self.observer = bus, clock, observer
        self.Ts = float(Ts)
        self.codec = codec if codec is not None else Codec()
        self.realtime = bool(realtime)
        self.expect_bench_truth = bool(expect_bench_truth)
        self.answer_timeout_s = float(answer_timeout_s)
        self.pump = pump
        self.ecu_status: dict | None = None   # signals of the last valid ECU_Status
        self.dropped: dict[str, int] = {}
        self._meas_mod = self.codec.tick_modulus(MEAS)
        self._bench_mod = self.codec.tick_modulus(BENCH)
        self._where = "waiting for the ECU"

    # ---- receiving ---------------------------------------------------------
    def _recv(self, timeout: float):
        if self.pump is not None:
            msg = self.bus.recv(timeout=0.0)
            if msg is not None:
                return msg
            self.pump()
            msg = self.bus.recv(timeout=0.0)
            if msg is not None:
                return msg
            timeout = min(timeout, 1e-3)  # the in-process ECU had nothing to say: let time pass
        t0 = self.clock.now()
        msg = self.bus.recv(timeout=timeout)
        if msg is None:
            self.clock.sleep_until(t0 + timeout)  # a test's manual clock moves on too
        return msg

    def _next(self, deadline: float, what: str):
        """The next decoded frame of the ECU, or BusTimeout at `deadline`."""
        while True:
            remaining = deadline - self.clock.now()
            if remaining <= 0:
                raise BusTimeout(f"no {what} from the ECU within {self.answer_timeout_s:g} s "
                                 f"({self._where})")
            msg = self._recv(min(remaining, 0.1))
            if msg is None:
                continue
            d = self.codec.decode(msg)
            if d.name == STATUS and d.status in ("ok", "counter"):
                self.ecu_status = d.signals
            elif d.status not in ("ok", "counter") and d.name in (MEAS, BENCH, STATUS):
                self.dropped[d.status] = self.dropped.get(d.status, 0) + 1
                continue
            return d

    def wait_for_ecu(self, timeout_s: float) -> dict:
        """Block until a valid `ECU_Status` arrives (SPEC §8.3 start-up); its signals."""
        deadline = self.clock.now() + timeout_s
        self._where = "waiting for the ECU"
        while True:
            d = self._next(deadline, "ECU_Status")
            if d.name == STATUS:
                return d.signals

    def _await_status(self, trial: int, states: tuple[str, ...]) -> dict:
        deadline = self.clock.now() + self.answer_timeout_s
        while True:
            d = self._next(deadline, f"ECU_Status {'/'.join(states)} for trial {trial}")
            if d.name == STATUS and d.signals["Status_Trial"] == trial and d.signals["Status_State"] in states:
                return d.signals

    def _check_status(self, trial: int, d) -> None:
        s = d.signals
        if s["Status_State"] in ("idle", "safe_state", "fault") or s["Status_Trial"] != trial:
            raise BusError(f"the ECU left trial {trial}: state {s['Status_State']}, trial "
                           f"{s['Status_Trial']}, fault {s['Status_Fault']} ({self._where})")

    # ---- a trial -----------------------------------------------------------
    def start_trial(self, trial: int, n_ticks: int) -> None:
        self._where = f"start of trial {trial}"
        self.bus.send(self.codec.encode(CTRL, {"TrialCtrl_Request": "start", "TrialCtrl_Trial": trial,
                                               "TrialCtrl_Ticks": n_ticks}))
        self._await_status(trial, ("running",))

    def abort(self, trial: int = 0) -> None:
        self.bus.send(self.codec.encode(CTRL, {"TrialCtrl_Request": "abort", "TrialCtrl_Trial": trial,
                                               "TrialCtrl_Ticks": 0}))

    def run_trial(self, trial: int, current) -> BusTrial:
        """Play `current` (N,) [mA] as trial `trial` (>= 1) and return what came back."""
        u = np.ascontiguousarray(current, dtype=np.float64)
        n = u.shape[0]
        self.start_trial(trial, n)
        out = BusTrial(t=np.arange(n) * self.Ts, current=u.copy(), torque_meas=np.full(n, np.nan),
                       x_hat=np.empty((n, 2)), torque_true=np.full(n, np.nan),
                       piston_pos=np.full(n, np.nan), chamber_pressure=np.full(n, np.nan),
                       spool_pos=np.full(n, np.nan), arrival_s=np.full(n, np.nan),
                       has_bench_truth=self.expect_bench_truth)
        self.observer.reset()
        try:
            if self.realtime:
                self._realtime(trial, u, out)
            else:
                self._lockstep(trial, u, out)
        except BusError:
            try:
                self.abort(trial)
            except Exception:  # the bus may be what failed; the original error says more
                pass
            raise
        done = self.ecu_status if (self.ecu_status and self.ecu_status["Status_Trial"] == trial
                                   and self.ecu_status["Status_State"] == "done") else None
        if done is None:
            self._where = f"end of trial {trial}"
            done = self._await_status(trial, ("done",))
        out.ecu_deadline_misses = int(done["Status_DeadlineMisses"]) if "Status_DeadlineMisses" in done else None
        out.ecu_rejected_cmds = int(done["Status_RejectedCmds"]) if "Status_RejectedCmds" in done else None
        out.dropped_frames = dict(self.dropped)
        return out

    def _lockstep(self, trial: int, u: np.ndarray, out: BusTrial) -> None:
        send, enc, step = self.bus.send, self.codec.encode, self.observer.step
        x = np.array(self.observer.x_hat0, dtype=float)
        bench = self.expect_bench_truth
        mmod, bmod = self._meas_mod, self._bench_mod
        for k in range(u.shape[0]):
            self._where = f"trial {trial}, tick {k}"
            send(enc(CMD, {"ClutchCmd_Current": u[k], "ClutchCmd_Tick": k}))
            deadline = self.clock.now() + self.answer_timeout_s
            got_meas, got_bench = False, not bench
            while not (got_meas and got_bench):
                d = self._next(deadline, "ECU_BenchTruth" if got_meas else "ECU_ClutchMeas")
                if d.name == MEAS and not got_meas and d.signals["ClutchMeas_Tick"] == k % mmod:
                    out.torque_meas[k] = d.signals["ClutchMeas_Torque"]
                    out.arrival_s[k] = self.clock.now()
                    got_meas = True
                elif d.name == BENCH and got_meas and not got_bench and d.signals["Bench_Tick"] == k % bmod:
                    out.torque_true[k] = d.signals["Bench_TorqueTrue"]
                    out.piston_pos[k] = d.signals["Bench_PistonPos"]
                    got_bench = True
                elif d.name == STATUS:
                    self._check_status(trial, d)
            out.x_hat[k] = x
            x = step(u[k], out.torque_meas[k])

    def _realtime(self, trial: int, u: np.ndarray, out: BusTrial) -> None:
        n = u.shape[0]
        send, enc, step = self.bus.send, self.codec.encode, self.observer.step
        mmod, bmod = self._meas_mod, self._bench_mod
        x = np.array(self.observer.x_hat0, dtype=float)
        send(enc(CMD, {"ClutchCmd_Current": u[0], "ClutchCmd_Tick": 0}))
        k_next = 0          # the next tick whose measurement the observer needs
        last_y = np.nan
        while k_next < n:
            self._where = f"trial {trial}, tick {k_next} (real time)"
            d = self._next(self.clock.now() + self.answer_timeout_s, "ECU_ClutchMeas")
            if d.name == MEAS:
                k = k_next + (d.signals["ClutchMeas_Tick"] - k_next) % mmod
                if k >= n:
                    continue
                y = d.signals["ClutchMeas_Torque"]
                out.torque_meas[k] = y
                out.arrival_s[k] = self.clock.now()
                if k + 1 < n:
                    send(enc(CMD, {"ClutchCmd_Current": u[k + 1], "ClutchCmd_Tick": k + 1}))
                # ticks whose measurement never came: hold the last one (SPEC leaves it to the TCU)
                for j in range(k_next, k):
                    out.missing += 1
                    out.x_hat[j] = x
                    x = step(u[j], last_y if np.isfinite(last_y) else y)
                out.x_hat[k] = x
                x = step(u[k], y)
                last_y = y
                k_next = k + 1
            elif d.name == BENCH and k_next > 0:
                last = k_next - 1
                k = last - (last - d.signals["Bench_Tick"]) % bmod
                if k >= 0:
                    out.torque_true[k] = d.signals["Bench_TorqueTrue"]
                    out.piston_pos[k] = d.signals["Bench_PistonPos"]
            elif d.name == STATUS:
                if d.signals["Status_State"] == "done" and d.signals["Status_Trial"] == trial:
                    break
                self._check_status(trial, d)
        # the bench truth of the last tick follows its measurement
        if self.expect_bench_truth and not np.isfinite(out.torque_true[n - 1]):
            deadline = self.clock.now() + self.answer_timeout_s
            while True:
                d = self._next(deadline, "ECU_BenchTruth of the last tick")
                if d.name == BENCH and d.signals["Bench_Tick"] == (n - 1) % bmod:
                    out.torque_true[n - 1] = d.signals["Bench_TorqueTrue"]
                    out.piston_pos[n - 1] = d.signals["Bench_PistonPos"]
                    break
                if d.name == STATUS and d.signals["Status_State"] == "done":
                    break
        for j in range(k_next, n):  # measurements lost at the very end
            out.missing += 1
            out.x_hat[j] = x
            x = step(u[j], last_y)


def timing_stats(trials: list[BusTrial], Ts: float) -> dict:
    """Tick-period jitter of the measurements' arrival, over trials: |period - Ts|
    per consecutive pair of ticks, median / p99 / max in ms; plus the ECU's
    deadline misses and the samples that never came."""
    dev = []
    for tr in trials:
        a = tr.arrival_s
        ok = np.isfinite(a[1:]) & np.isfinite(a[:-1])
        dev.append(np.abs(np.diff(a)[ok] - Ts))
    dev = np.concatenate(dev) if dev else np.zeros(0)
    misses = [tr.ecu_deadline_misses for tr in trials]
    return {
        "period_jitter_ms": {
            "median": float(np.median(dev) * 1e3) if dev.size else None,
            "p99": float(np.percentile(dev, 99) * 1e3) if dev.size else None,
            "max": float(dev.max() * 1e3) if dev.size else None,
        },
        "deadline_misses": int(sum(m for m in misses if m is not None)) if any(m is not None for m in misses) else None,
        "missing_samples": int(sum(tr.missing for tr in trials)),
        "trials": len(trials),
    }
