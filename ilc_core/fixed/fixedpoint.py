"""Fixed-point (kernel="q") observer and learning update: the Python layer.

What an FPU-less TCU runs, as int32 kernels in `_fixed_kernels.pyx`; this
module quantises the float64 arguments of the shared API
(docs/algorithms.md §5) into the Q-formats of `ilc_core.fixed.tables.FORMATS`,
owns the buffers, calls the kernel and dequantises the result.

* `QObserver(params, gains, Ts, substeps)`: reset/state/step/run as the
  float64 observer; states Q39 m, current Q16 mA, torque Q16 N m.
* `proposed_update(...)`, `conventional_update(...)`: one learning update
  on the Q-filtered errors ey = Q(y_d - y), ep = Q(z_d' - C phi)
  (docs/algorithms.md §2.3); torque and its error Q20 N m (filter
  headroom), output Q16 mA clipped to [0, 1200] mA.
* `qfilter(x, cutoff_hz, Ts, fmt)`, `derivatives(s, Ts, fmt)` and
  `model_eval(params, x1, x2)` expose the building blocks for tests.

Design-time work (tables, coefficient quantisation) is float64 and runs
once per parameter set; the per-tick and per-trial paths are integer only.
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy import signal

from ilc_core.fixed import _fixed_kernels as _k
from ilc_core.errors import ConfigError, NonFiniteError, ShapeError
from clutch_model.params import ClutchParams
from ilc_core.fixed.tables import FORMATS, ModelTables, block_exponent, build_model_tables, quantize, to_physical

U_MIN, U_MAX = 0.0, 1200.0   # input limits [mA] (SPEC §6)
PADLEN = 9
#: Q-formats of the six error signals of eq. 6, in the order of the gains
#: G0y, G1y, G2y, G0x, G1x, G2x: y Q20, y' Q8, y'' Q4, z Q39, z' (pf) Q30, z'' (pf') Q20.
ERROR_Q = (20, 8, 4, 39, 30, 20)
Y_LEARN_Q = 20                # measured torque in the learning update [N m]
Y_REF_Q = (20, 8, 4)          # y_d, y_d', y_d''
Z_REF_Q = (39, 30, 20)        # z_d, z_d', z_d''


@lru_cache(maxsize=8)
def model_tables(params: ClutchParams, x1_max: float | None = None) -> ModelTables:
    """Quantised tables of `params` (cached: ClutchParams is frozen)."""
    return build_model_tables(params, x1_max)


@lru_cache(maxsize=8)
def _qtables(params: ClutchParams) -> "_k.QTables":
    return _k.QTables(model_tables(params))


def coefficient(value: float, headroom_bits: int = 1) -> tuple[int, int]:
    """(mantissa, q) of a positive or negative constant with a block exponent."""
    value = float(value)
    q = block_exponent(value, headroom_bits)
    return max(-(2**31), min(2**31 - 1, math.floor(value * 2.0**q + 0.5))), q


@lru_cache(maxsize=32)
def qfilter_coefficients(cutoff_hz: float, Ts: float) -> np.ndarray:
    """(5,) int32 Q30 (read-only, cached): b0, b1, b2, a1, a2 of the second-order Butterworth."""
    nyq = 0.5 / Ts
    if not 0.0 < cutoff_hz < nyq:
        raise ConfigError(f"Q-filter cutoff {cutoff_hz!r} Hz must lie in (0, {nyq:g}) Hz")
    b, a = signal.butter(2, cutoff_hz / nyq)
    c = quantize(np.array([b[0], b[1], b[2], a[1], a[2]]), 30)
    c.flags.writeable = False
    return c


@lru_cache(maxsize=32)
def deriv_constants(Ts: float) -> tuple:
    """((1/(2Ts), q), (1/Ts, q), (1/Ts^2, q)) as block-exponent int32 constants."""
    if not Ts > 0:
        raise ConfigError(f"Ts must be > 0, got {Ts!r}")
    return tuple(coefficient(v) for v in (0.5 / Ts, 1.0 / Ts, 1.0 / Ts**2))


def _vec(x, n=None, name="array") -> np.ndarray:
    a = np.ascontiguousarray(x, dtype=np.float64)
    if a.ndim != 1 or (n is not None and a.shape[0] != n):
        raise ShapeError(f"{name} must be a 1-D array" + (f" of length {n}" if n else "") + f", got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise NonFiniteError(f"{name} must be finite")
    return a


def qfilter(x, cutoff_hz: float, Ts: float, q: int = Y_LEARN_Q) -> np.ndarray:
    """Fixed-point zero-phase Q-filter of x (N,) [physical units], the
    signal held in Q(q); returns the dequantised (N,) float64."""
    xv = _vec(x, name="x")
    if xv.shape[0] <= PADLEN:
        raise ShapeError(f"the Q-filter needs more than {PADLEN} samples, got {xv.shape[0]}")
    xi = quantize(xv, q)
    out = np.empty_like(xi)
    _k.filtfilt(xi, qfilter_coefficients(cutoff_hz, Ts), np.empty(xi.shape[0] + 2 * PADLEN, np.int32), out)
    return to_physical(out, q)


def derivatives(s, Ts: float, q_in: int = Y_LEARN_Q, q_d1: int = 8, q_d2: int = 4) -> np.ndarray:
    """(3, N): s and its fixed-point first and second derivatives (dequantised)."""
    sv = _vec(s, name="s")
    if sv.shape[0] < 3:
        raise ShapeError("derivatives need at least 3 samples")
    si = quantize(sv, q_in)
    d1 = np.empty_like(si)
    d2 = np.empty_like(si)
    _k.derivs(si, deriv_constants(Ts), q_in, q_d1, q_d2, d1, d2)
    return np.vstack([to_physical(si, q_in), to_physical(d1, q_d1), to_physical(d2, q_d2)])


def model_eval(params: ClutchParams, x1, x2) -> dict[str, np.ndarray]:
    """Fixed-point model at (x1, x2) [m] (broadcast): v [m/s], P_p [Pa],
    dv_dx2 [1/s], h [N m], lg_lf_h [N m/(mA s^2)], f2 [m/s] (drift, u = 0),
    dequantised; plus the raw int32 results under "q_<name>"."""
    a1, a2 = np.broadcast_arrays(np.asarray(x1, float), np.asarray(x2, float))
    q1 = quantize(a1.ravel(), "x1")
    q2 = quantize(a2.ravel(), "x2")
    raw = np.empty((5, q1.shape[0]), dtype=np.int32)
    qt = _qtables(params)
    qt.flow(q1, q2, raw)
    f2 = np.empty_like(q1)
    qt.spool_drift(q2, np.ascontiguousarray(raw[1]), f2)
    names = (("v", "v"), ("P_p", "P"), ("dv_dx2", 24), ("h", "h"), ("lg_lf_h", "lglfh"))
    out = {}
    for j, (name, fmt) in enumerate(names):
        out[name] = to_physical(raw[j], fmt).reshape(a1.shape)
        out["q_" + name] = raw[j].reshape(a1.shape).copy()
    out["f2"] = to_physical(f2, "v").reshape(a1.shape)
    out["q_f2"] = f2.reshape(a1.shape)
    return out


# ---------------------------------------------------------------------------
# observer

def quantize_gain_table(table: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(M, 2) float [m/s per N m] -> mantissa (M, 2) int32 with |mant| in
    [2^29, 2^30) and exponent (M, 2) int32 fraction bits (0 -> mant 0)."""
    t = np.asarray(table, dtype=np.float64)
    mant = np.zeros(t.shape, dtype=np.int32)
    expo = np.full(t.shape, 30, dtype=np.int32)
    for idx, v in np.ndenumerate(t):
        if v != 0.0 and math.isfinite(v):
            q = 29 - math.frexp(abs(v))[1] + 1     # |v| 2^q in [2^29, 2^30)
            expo[idx] = q
            mant[idx] = int(quantize(v, q))
    return mant, expo


class QObserver:
    """Fixed-point twin of the float64 observer (docs/algorithms.md §1, §5).

    Parameters
    ----------
    params : nominal ClutchParams; gains : ObserverGains (float table K(x1),
    (M, 2) [m/s per N m] on M nodes over [0, x1_max]); Ts [s]; substeps.

    The gain table keeps its own grid (index computed by one multiply,
    Q24 fraction) with a per-entry exponent; state Q39 m, u Q16 mA,
    y Q16 N m.
    """

    def __init__(self, params: ClutchParams, gains, Ts: float, substeps: int):
        if not Ts > 0 or int(substeps) < 1:
            raise ConfigError(f"QObserver needs Ts > 0 and substeps >= 1, got {Ts!r}, {substeps!r}")
        tables = model_tables(params, max(float(gains.x1_max), 1e-9))
        self.tables = tables
        self.mant, self.expo = quantize_gain_table(gains.table)
        idx_scale, idx_q = coefficient((gains.points - 1) / gains.x1_max)
        hstep = int(quantize(Ts / int(substeps), "t"))
        # the clamp box rounds inwards, so a dequantised estimate never leaves the float box
        self.x1_max_q = int(math.floor(gains.x1_max * 2.0 ** FORMATS["x1"].q))
        self.x2_max_q = int(math.floor(gains.x2_max * 2.0 ** FORMATS["x2"].q))
        self._k = _k.QObserverKernel(_k.QTables(tables), self.mant, self.expo, idx_scale, idx_q, hstep,
                                     self.x1_max_q, self.x2_max_q, int(substeps))
        self.Ts, self.substeps = float(Ts), int(substeps)

    def reset(self, x1: float, x2: float) -> None:
        self._k.reset(int(quantize(x1, "x1")), int(quantize(x2, "x2")))

    def state_q(self) -> tuple[int, int]:
        """(x1, x2) as stored, Q39 m."""
        return self._k.state()

    def state(self) -> np.ndarray:
        return to_physical(np.array(self._k.state()), "x1")

    def step(self, u: float, y: float) -> np.ndarray:
        x = self._k.step(int(quantize(u, "u")), int(quantize(y, "h")))
        return to_physical(np.array(x), "x1")

    def run_q(self, u_q: np.ndarray, y_q: np.ndarray) -> np.ndarray:
        """Integer run: u_q Q16 mA, y_q Q16 N m (N,) int32 -> (N, 2) int32 Q39."""
        u_q = np.ascontiguousarray(u_q, dtype=np.int32)
        y_q = np.ascontiguousarray(y_q, dtype=np.int32)
        if u_q.ndim != 1 or y_q.shape != u_q.shape or u_q.shape[0] == 0:
            raise ShapeError("u_q and y_q must be non-empty (N,) int32 arrays")
        out = np.empty((u_q.shape[0], 2), dtype=np.int32)
        self._k.run(u_q, y_q, out)
        return out

    def run(self, u: np.ndarray, y: np.ndarray, out: np.ndarray) -> None:
        """Fill out (N, 2) float64 [m] with x_hat[0..N-1] from the current state."""
        u = _vec(u, name="current")
        y = _vec(y, u.shape[0], name="torque_meas")
        if out.shape != (u.shape[0], 2):
            raise ShapeError(f"out must have shape ({u.shape[0]}, 2), got {out.shape}")
        out[...] = to_physical(self.run_q(quantize(u, "u"), quantize(y, "h")), "x1")


# ---------------------------------------------------------------------------
# learning laws

def _law_inputs(u, y, x_hat, y_ref, n_rows_ref=3):
    u = _vec(u, name="u")
    n = u.shape[0]
    if n <= 3 * PADLEN:
        raise ShapeError(f"a trial needs more than {3 * PADLEN} ticks, got {n}")
    y = _vec(y, n, name="y")
    x_hat = np.ascontiguousarray(x_hat, dtype=np.float64)
    y_ref = np.ascontiguousarray(y_ref, dtype=np.float64)
    if x_hat.shape != (n, 2) or y_ref.shape != (n_rows_ref, n):
        raise ShapeError(f"x_hat must be ({n}, 2) and y_ref (3, {n}); got {x_hat.shape}, {y_ref.shape}")
    if not (np.all(np.isfinite(x_hat)) and np.all(np.isfinite(y_ref))):
        raise NonFiniteError("x_hat and y_ref must be finite")
    yr = np.vstack([quantize(y_ref[j], Y_REF_Q[j]) for j in range(3)])
    return n, quantize(u, "u"), quantize(y, Y_LEARN_Q), quantize(x_hat, "x1"), yr


def _buffers(n):
    return np.empty(n + 2 * PADLEN, np.int32), np.empty((6, n), np.int32), np.empty(n, np.int32)


def quantize_gain_rows(G: np.ndarray, error_q=ERROR_Q) -> tuple[np.ndarray, np.ndarray]:
    """(R, N) float gains -> mantissas (R, N) int32 with one block exponent
    per row, and the shifts (R,) that bring gain * error to Q16 mA."""
    G = np.ascontiguousarray(G, dtype=np.float64)
    mant = np.empty(G.shape, dtype=np.int32)
    sh = np.empty(G.shape[0], dtype=np.intc)
    for j in range(G.shape[0]):
        q = block_exponent(G[j])
        mant[j] = quantize(G[j], q)
        sh[j] = q + error_q[j] - FORMATS["u"].q
    return mant, sh


def proposed_update(params: ClutchParams, u, y, x_hat, y_ref, z_ref, G, cutoff_hz: float,
                    Ts: float) -> np.ndarray:
    """Eq. 6 in fixed point (docs/algorithms.md §3.1); returns u_{i+1} (N,) [mA]."""
    n, uq, yq, xq, yr = _law_inputs(u, y, x_hat, y_ref)
    z_ref = np.ascontiguousarray(z_ref, dtype=np.float64)
    G = np.ascontiguousarray(G, dtype=np.float64)
    if z_ref.shape != (3, n) or G.shape != (6, n):
        raise ShapeError(f"z_ref must be (3, {n}) and G (6, {n}); got {z_ref.shape}, {G.shape}")
    if not (np.all(np.isfinite(z_ref)) and np.all(np.isfinite(G))):
        raise NonFiniteError("z_ref and G must be finite")
    zr = np.vstack([quantize(z_ref[j], Z_REF_Q[j]) for j in range(3)])
    Gm, Gsh = quantize_gain_rows(G)
    work, sig, out = _buffers(n)
    _qtables(params).proposed(uq, yq, xq, yr, zr, Gm, Gsh, qfilter_coefficients(cutoff_hz, Ts),
                              deriv_constants(Ts), int(quantize(U_MIN, "u")), int(quantize(U_MAX, "u")),
                              work, sig, out)
    return to_physical(out, "u")


def conventional_update(params: ClutchParams, u, y, x_hat, y_ref, s0: float, s1: float, s2_cap: float,
                        cutoff_hz: float, Ts: float, *, return_s2: bool = False):
    """Ahn et al. in fixed point (docs/algorithms.md §3.2); returns u_{i+1}
    (N,) [mA] (and s2(t) (N,) [mA/(N m/s^2)] with return_s2)."""
    if not s2_cap > 0:
        raise ConfigError(f"s2_cap must be > 0, got {s2_cap!r}")
    n, uq, yq, xq, yr = _law_inputs(u, y, x_hat, y_ref)
    s0m, s0q = coefficient(float(s0))
    s1m, s1q = coefficient(float(s1))
    q_s2 = min(block_exponent(s2_cap), 54)
    cap = int(quantize(s2_cap, q_s2))
    work, sig, out = _buffers(n)
    _qtables(params).conventional(uq, yq, xq, yr, s0m, s0q + ERROR_Q[0] - 16, s1m, s1q + ERROR_Q[1] - 16,
                                  cap, q_s2, qfilter_coefficients(cutoff_hz, Ts), deriv_constants(Ts),
                                  int(quantize(U_MIN, "u")), int(quantize(U_MAX, "u")), work, sig, out)
    res = to_physical(out, "u")
    if return_s2:
        return res, to_physical(sig[3], q_s2)
    return res


def plead_update(u, y, y_ref0, L: float, lead: int, cutoff_hz: float, Ts: float) -> np.ndarray:
    """P-type with phase lead in fixed point (docs/algorithms.md §3.3):
    Q[u + L e(t + lead)], e = Q(y_d - y); returns u_{i+1} (N,) [mA], clipped.

    u Q16 mA, y and y_d Q20 N m, L [mA/(N m)] a block-exponent constant."""
    u = _vec(u, name="u")
    n = u.shape[0]
    if n <= 3 * PADLEN:
        raise ShapeError(f"a trial needs more than {3 * PADLEN} ticks, got {n}")
    y = _vec(y, n, name="y")
    y_ref0 = _vec(y_ref0, n, name="y_ref0")
    lead = int(lead)
    if lead < 0:
        raise ConfigError(f"plead lead must be >= 0 ticks, got {lead}")
    Lm, Lq = coefficient(float(L))
    work, sig, out = _buffers(n)
    _k.plead(quantize(u, "u"), quantize(y, Y_LEARN_Q), quantize(y_ref0, Y_LEARN_Q), Lm,
             Lq + Y_LEARN_Q - FORMATS["u"].q, lead, qfilter_coefficients(cutoff_hz, Ts),
             int(quantize(U_MIN, "u")), int(quantize(U_MAX, "u")), work, sig[0], out)
    return to_physical(out, "u")
