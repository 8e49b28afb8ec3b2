"""One trial as the TCU saw it on the bus (`BusTrial`), what it may lack and
still be learned from (`SampleBudget`, `bridge`), and the timing report over
trials (`timing_stats`)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from clutch_ilc.learning.loop import TrialData
from clutch_ilc.tcu.errors import AbortReason, TrialAborted


@dataclass(frozen=True)
class SampleBudget:
    """How many bad ticks a trial may have and still be learned from.

    A tick is bad when its measurement (or, where expected, its bench truth)
    never came or failed its checks; each ECU deadline miss (a tick run on the
    held current, real time) counts as one more.  A trial is kept when it has
    at most `max_share` x N bad ticks (5 %: 20 of 400) and no two adjacent
    ticks with a missing measurement, nor two with missing bench truth; its
    missing samples are bridged by the mean of the two neighbours (the
    neighbour at the ends).  Why so many: the laws low-pass the error (Q-filter,
    50 Hz at 1 kHz) before they use it, so an isolated bridged sample moves
    the update by a fraction of its own error, and a deadline miss replaces
    u_k by u_(k-1) of a smooth profile.  At 1 % frame loss in both directions
    a real-time trial has ~12 bad ticks on average, so ~1 % of trials are
    discarded.
    """

    max_share: float = 0.05

    def limit(self, n_ticks: int) -> int:
        return int(self.max_share * n_ticks)

    def apply(self, trial: int, out: "BusTrial") -> None:
        """Keep trial `trial` (`out`, bridging its few bad samples in place; sets
        `out.bad_ticks`) or raise TrialAborted."""
        meas_bad = ~np.isfinite(out.torque_meas)
        bench_bad = ~np.isfinite(out.torque_true) if out.has_bench_truth else np.zeros_like(meas_bad)
        misses = out.ecu_deadline_misses or 0
        out.bad_ticks = int((meas_bad | bench_bad).sum()) + misses
        limit = self.limit(out.torque_meas.shape[0])
        if out.bad_ticks > limit:
            raise TrialAborted(f"trial {trial}: {int(meas_bad.sum())} measurements and {int(bench_bad.sum())} "
                               f"bench samples missing, {misses} deadline misses: more than the budget of "
                               f"{limit} bad ticks", AbortReason.BAD_SAMPLES)
        for bad in (meas_bad, bench_bad):
            if np.any(bad[1:] & bad[:-1]):
                raise TrialAborted(f"trial {trial}: two adjacent samples missing", AbortReason.ADJACENT_BAD_SAMPLES)
        if meas_bad.any():
            bridge(out.torque_meas, meas_bad)
        if out.has_bench_truth and bench_bad.any():
            bridge(out.torque_true, bench_bad)
            bridge(out.piston_pos, bench_bad)


def bridge(values: np.ndarray, bad: np.ndarray) -> None:
    """Fill `values[bad]` in place: mean of the neighbours, the neighbour at the ends."""
    n = values.shape[0]
    for k in np.flatnonzero(bad):
        left = values[k - 1] if k > 0 else values[k + 1]
        right = values[k + 1] if k + 1 < n else values[k - 1]
        values[k] = 0.5 * (left + right)


@dataclass
class TrialTiming:
    """What the timing report needs of one bus trial (see `timing_stats`)."""

    arrival_s: np.ndarray
    missing: int = 0
    ecu_deadline_misses: int | None = None
    rx_drops: int | None = None


@dataclass(kw_only=True)
class BusTrial(TrialData):
    """One trial as the TCU saw it: the `TrialData` the learning loop takes
    (bench truth NaN where the ECU sends none; chamber_pressure and spool_pos
    NaN: not on the bus), plus, arrays shape (N,):

    current [mA] (commanded); arrival_s [s] clock time at which each
    measurement was handled (NaN if it never came); missing: measurements that
    never came; ecu_deadline_misses, ecu_rejected_cmds: the ECU's counts of
    the trial from its last `ECU_Status` (None if it sent none); rx_drops:
    frames the kernel dropped during the trial because the TCU's SocketCAN
    receive buffer was full (None on other buses: can_bridge.socketcan).
    """

    current: np.ndarray
    arrival_s: np.ndarray
    missing: int = 0
    bad_ticks: int = 0
    retries: int = 0
    ecu_deadline_misses: int | None = None
    ecu_rejected_cmds: int | None = None
    has_bench_truth: bool = True
    dropped_frames: dict = field(default_factory=dict)
    rx_drops: int | None = None

    @property
    def timing(self) -> TrialTiming:
        return TrialTiming(self.arrival_s, self.missing, self.ecu_deadline_misses, self.rx_drops)


def timing_stats(trials: list[TrialTiming], Ts: float) -> dict:
    """Tick-period jitter of the measurements' arrival, over trials: |period - Ts|
    per consecutive pair of ticks, median / p99 / max in ms; plus the ECU's
    deadline misses, the samples that never came and, on SocketCAN, the frames
    the kernel dropped because the receive buffer was full (else None)."""
    dev = []
    for tr in trials:
        a = tr.arrival_s
        ok = np.isfinite(a[1:]) & np.isfinite(a[:-1])
        dev.append(np.abs(np.diff(a)[ok] - Ts))
    dev = np.concatenate(dev) if dev else np.zeros(0)
    misses = [tr.ecu_deadline_misses for tr in trials]
    drops = [tr.rx_drops for tr in trials if tr.rx_drops is not None]
    return {
        "period_jitter_ms": {
            "median": float(np.median(dev) * 1e3) if dev.size else None,
            "p99": float(np.percentile(dev, 99) * 1e3) if dev.size else None,
            "max": float(dev.max() * 1e3) if dev.size else None,
        },
        "deadline_misses": int(sum(m for m in misses if m is not None)) if any(m is not None for m in misses) else None,
        "missing_samples": int(sum(tr.missing for tr in trials)),
        "rx_buffer_drops": int(sum(drops)) if drops else None,
        "trials": len(trials),
    }
