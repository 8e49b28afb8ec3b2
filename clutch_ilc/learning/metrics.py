"""Per-trial metrics of SPEC §7, computed on bench-only signals.

The error is taken on the noise-free clutch torque of the plant (no sensor
lag, no noise), sampled at the start of each tick: e_i = y_d - h(x_p).
"""
from __future__ import annotations

import numpy as np

from ilc_core.errors import ShapeError


def tracking_errors(torque_ref: np.ndarray, torque_true: np.ndarray) -> tuple[float, float]:
    """RMSE and max |e| [N m] of one trial; both arrays shape (N,) [N m]."""
    torque_ref = np.asarray(torque_ref, dtype=float)
    torque_true = np.asarray(torque_true, dtype=float)
    if torque_ref.shape != torque_true.shape or torque_ref.ndim != 1:
        raise ShapeError(f"torque arrays must share one 1-D shape, got {torque_ref.shape} and {torque_true.shape}")
    e = torque_ref - torque_true
    return float(np.sqrt(np.mean(e * e))), float(np.max(np.abs(e)))


def converged_max_error(max_errors, last: int = 10) -> float:
    """Mean of MAX_i over the last `last` trials [N m]."""
    m = np.asarray(max_errors, dtype=float)
    if m.size == 0:
        raise ShapeError("no trials")
    return float(np.mean(m[-last:]))


def moving_average(values, window: int = 10) -> np.ndarray:
    """Trailing moving average; the first window-1 entries average what exists."""
    v = np.asarray(values, dtype=float)
    c = np.cumsum(np.insert(v, 0, 0.0))
    n = np.arange(1, v.size + 1)
    lo = np.maximum(n - window, 0)
    return (c[n] - c[lo]) / (n - lo)


def is_monotonic(max_errors, window: int = 10, tolerance: float = 0.05) -> bool:
    """SPEC §7: the `window`-trial moving average of MAX_i never rises more
    than `tolerance` (relative) above its running minimum."""
    ma = moving_average(max_errors, window)
    if ma.size == 0:
        return True
    running_min = np.minimum.accumulate(ma)
    return bool(np.all(ma <= running_min * (1.0 + tolerance)))


def input_roughness(current: np.ndarray, t: np.ndarray, t_end: float = 0.1) -> float:
    """RMS of the second difference of the input over t < t_end [mA]."""
    current = np.asarray(current, dtype=float)
    sel = current[np.asarray(t) < t_end]
    if sel.size < 3:
        raise ShapeError("input_roughness needs at least 3 samples before t_end")
    d2 = np.diff(sel, 2)
    return float(np.sqrt(np.mean(d2 * d2)))


def trials_to(max_errors, threshold_nm: float) -> int | None:
    """SPEC §7 trial efficiency: the first trial i (1-based) with MAX_j <= threshold
    for every j >= i, or None if the last trial is above it."""
    m = np.asarray(max_errors, dtype=float)
    if m.ndim != 1:
        raise ShapeError(f"max_errors must be 1-D, got shape {m.shape}")
    above = np.flatnonzero(~(m <= threshold_nm))   # NaN counts as above
    if above.size == 0:
        return 1 if m.size else None
    last = int(above[-1])
    return last + 2 if last + 1 < m.size else None


def max_error_at(max_errors, trial: int = 10) -> float | None:
    """MAX_trial [N m], the max error of trial `trial` (1-based); None if the run is shorter."""
    if trial < 1:
        raise ValueError(f"trial numbers start at 1, got {trial}")
    m = np.asarray(max_errors, dtype=float)
    return float(m[trial - 1]) if m.size >= trial else None


def trial_efficiency(max_errors) -> dict:
    """The SPEC §7 trial-efficiency metrics: trials_to_5nm, trials_to_2nm, max_error_at_10."""
    return {"trials_to_5nm": trials_to(max_errors, 5.0),
            "trials_to_2nm": trials_to(max_errors, 2.0),
            "max_error_at_10": max_error_at(max_errors, 10)}
