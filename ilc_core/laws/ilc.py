"""Learning laws (SPEC §6): one update per trial, on the stored trial.

Every law maps the stored trial i (current u_i (N,) [mA], measured torque
y_i (N,) [N m], observer estimate x_hat_i (N, 2) [m], row k at t_k) to the
next input u_{i+1} (N,) [mA], clipped to the input limits [0, 1200] mA.

Shared signal processing (docs/algorithms.md §2).  The Q-filter acts on the
*errors* (y_d - y_i and z_d' - C phi_i), which are then differentiated: the
reference passes through the same filter as the measurement, so a feature
the filtered measurement can never reproduce (the jump of y_d'' and z_d'' at
t_c) leaves no persistent residual for the update to integrate trial after
trial.

* Q-filter: zero-phase second-order Butterworth, forward-backward, exactly
  `scipy.signal.filtfilt(b, a, x)` with its defaults (odd extension of
  padlen = 3 max(len(a), len(b)) = 9 samples at each end, initial
  conditions lfilter_zi scaled by the first sample of each pass).
* Derivatives of a filtered signal s on the tick grid: first derivative by
  central differences, one-sided at both ends (= np.gradient(s, Ts));
  second derivative by the three-point stencil (s[k+1] - 2 s[k] + s[k-1]) / Ts^2
  inside, the end values copied from their neighbours.

Laws:

* proposed (paper eq. 6), `ProposedLaw`;
* conventional (paper §4.2.3, Ahn et al.), `ConventionalLaw`;
* practitioners' baseline `PleadLaw` (Bristow et al.): float64, oracle and fixed point.

Kernels: kernel="f64" (compiled, `_ilc.pyx`), "oracle" (NumPy/SciPy, this
module), "q" (fixed point, `ilc_core.fixed.fixedpoint`).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy import signal

from clutch_model.kernels import Kernel, parse_kernel
from ilc_core.errors import ConfigError, NonFiniteError, ShapeError
from ilc_core.fixed import fixedpoint
from clutch_model.model import ClutchModel
from clutch_model.params import ClutchParams
from ilc_core.reference import Reference

KERNELS = (Kernel.F64, Kernel.Q, Kernel.ORACLE)
U_MIN, U_MAX = 0.0, 1200.0  # input limits [mA] (SPEC §6)
#: filtfilt's default pad length for a second-order section: 3 * max(len(a), len(b))
PADLEN = 9


# ---------------------------------------------------------------------------
# settings

@dataclass(frozen=True)
class QFilterSettings:
    cutoff_hz: float = 50.0   # Butterworth cutoff of the zero-phase Q-filter [Hz]


@dataclass(frozen=True)
class ProposedGains:
    """Learning gains of eq. 6; each a scalar or an (N,) array (per tick).

    Units: G0y [mA/(N m)], G1y [mA/(N m/s)], G2y [mA/(N m/s^2)],
    G0x [mA/m], G1x [mA/(m/s)], G2x [mA/(m/s^2)].
    """

    G0y: float | np.ndarray = 0.0
    G1y: float | np.ndarray = 0.0
    G2y: float | np.ndarray = 0.0
    G0x: float | np.ndarray = 0.0
    G1x: float | np.ndarray = 0.0
    G2x: float | np.ndarray = 0.0

    ORDER = ("G0y", "G1y", "G2y", "G0x", "G1x", "G2x")

    def as_array(self, n: int) -> np.ndarray:
        """(6, N) float64 in the order G0y, G1y, G2y, G0x, G1x, G2x."""
        out = np.empty((6, n))
        for j, name in enumerate(self.ORDER):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.ndim == 0:
                out[j] = float(v)
            elif v.shape == (n,):
                out[j] = v
            else:
                raise ShapeError(f"gain {name} must be a scalar or shape ({n},), got {v.shape}")
        if not np.all(np.isfinite(out)):
            raise ConfigError("learning gains must be finite")
        return out

    def describe(self) -> dict:
        return {k: (float(v) if np.ndim(v) == 0 else "per-tick")
                for k, v in ((n, getattr(self, n)) for n in self.ORDER)}


@dataclass(frozen=True)
class ConventionalSettings:
    """Ahn et al. (paper §4.2.3), the [conventional] config section:
    u+ = u + s0 e + s1 e' + s2(t) e'', s2(t) = 1 / L_g L_f h(x_hat(t)) capped at s2_cap.

    s0 [mA/(N m)], s1 [mA/(N m/s)] constant (0 by default); s2_cap [mA/(N m/s^2)];
    the errors Q-filtered at error_cutoff_hz [Hz] before differentiation; an
    optional zero-phase Q on the whole update at update_cutoff_hz (0: the literal
    law, none; applied by the learning run, `clutch_ilc.learning.methods`).
    """

    s0: float = 0.0
    s1: float = 0.0
    s2_cap: float = 1.0e-4
    error_cutoff_hz: float = 50.0
    update_cutoff_hz: float = 0.0


@dataclass(frozen=True)
class PleadSettings:
    """Bristow et al. P-type with lead, the [plead] config section:
    u+ = Q[u + L e(t + d)], L [mA/(N m)], lead d = lead_ticks [ticks], Q (on the
    update and on the error) at cutoff_hz [Hz]."""

    L: float = 0.1
    lead_ticks: int = 20
    cutoff_hz: float = 10.0


# ---------------------------------------------------------------------------
# the shared signal processing, NumPy/SciPy oracle

def butter2(cutoff_hz: float, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Second-order low-pass Butterworth (b, a), each (3,), a[0] = 1."""
    nyq = 0.5 / Ts
    if not 0.0 < cutoff_hz < nyq:
        raise ConfigError(f"Q-filter cutoff {cutoff_hz!r} Hz must lie in (0, {nyq:g}) Hz")
    b, a = signal.butter(2, cutoff_hz / nyq)
    return np.ascontiguousarray(b, dtype=float), np.ascontiguousarray(a, dtype=float)


def qfilter_oracle(x: np.ndarray, cutoff_hz: float, Ts: float) -> np.ndarray:
    """Zero-phase Q-filter (N,) -> (N,): scipy.signal.filtfilt with its defaults."""
    b, a = butter2(cutoff_hz, Ts)
    return signal.filtfilt(b, a, np.asarray(x, dtype=float))


def derivatives_oracle(s: np.ndarray, Ts: float) -> np.ndarray:
    """(3, N): s, ds/dt (central, one-sided ends), d2s/dt2 (three-point, ends copied)."""
    s = np.asarray(s, dtype=float)
    d1 = np.gradient(s, Ts)
    d2 = np.empty_like(s)
    d2[1:-1] = (s[2:] - 2.0 * s[1:-1] + s[:-2]) / Ts**2
    d2[0], d2[-1] = d2[1], d2[-2]
    return np.vstack([s, d1, d2])


def proposed_oracle(model: ClutchModel, u, y, x_hat, y_ref, z_ref, gains: np.ndarray,
                    cutoff_hz: float, Ts: float) -> np.ndarray:
    """Eq. 6 in NumPy; y_ref, z_ref (3, N); gains (6, N); returns u_{i+1} (N,) [mA]."""
    ey = derivatives_oracle(qfilter_oracle(y_ref[0] - y, cutoff_hz, Ts), Ts)
    cphi = model.flow(x_hat[:, 0], x_hat[:, 1])["v"]          # C phi = f1(x_hat): g has no x1 row
    ep = derivatives_oracle(qfilter_oracle(z_ref[1] - cphi, cutoff_hz, Ts), Ts)
    G0y, G1y, G2y, G0x, G1x, G2x = gains
    du = (G0y * ey[0] + G1y * ey[1] + G2y * ey[2]
          + G0x * (z_ref[0] - x_hat[:, 0]) + G1x * ep[0] + G2x * ep[1])
    return np.clip(u + du, U_MIN, U_MAX)


def conventional_gain_oracle(model: ClutchModel, x_hat: np.ndarray, s2_cap: float) -> np.ndarray:
    """s2(t) = 1 / L_g L_f h(x_hat(t)) with 0 < s2 <= s2_cap [mA/(N m/s^2)], (N,)."""
    lglfh = model.lg_lf_h(x_hat[:, 0], x_hat[:, 1])
    safe = np.where(lglfh * s2_cap > 1.0, lglfh, 1.0)
    return np.where(lglfh * s2_cap > 1.0, 1.0 / safe, s2_cap)


def conventional_oracle(model: ClutchModel, u, y, x_hat, y_ref, s0: float, s1: float, s2_cap: float,
                        cutoff_hz: float, Ts: float) -> np.ndarray:
    """Ahn et al. in NumPy; y_ref (3, N); returns u_{i+1} (N,) [mA]."""
    ey = derivatives_oracle(qfilter_oracle(y_ref[0] - y, cutoff_hz, Ts), Ts)
    s2 = conventional_gain_oracle(model, x_hat, s2_cap)
    return np.clip(u + s0 * ey[0] + s1 * ey[1] + s2 * ey[2], U_MIN, U_MAX)


def plead_update(u, y, y_ref0, settings: PleadSettings, Ts: float) -> np.ndarray:
    """Practitioners' baseline: Q[u + L e(t + d)], e = Q(y_d - y), tail padded with the last value."""
    e = qfilter_oracle(np.asarray(y_ref0, float) - np.asarray(y, float), settings.cutoff_hz, Ts)
    d = int(settings.lead_ticks)
    if d > 0:
        e = np.concatenate([e[d:], np.full(min(d, e.shape[0]), e[-1])])[: e.shape[0]]
    return np.clip(qfilter_oracle(np.asarray(u, float) + settings.L * e, settings.cutoff_hz, Ts), U_MIN, U_MAX)


# ---------------------------------------------------------------------------
# Python layer

class _LawBase:
    """Validation and buffers shared by the laws; `update(trial)` is the loop's entry."""

    name = "law"

    def __init__(self, params: ClutchParams, reference: Reference, Ts: float, cutoff_hz: float, kernel: str):
        kernel = parse_kernel(kernel, KERNELS, ConfigError, "learning")
        self.params, self.kernel, self.Ts = params, kernel, float(Ts)
        self.model = ClutchModel(params)
        self.n = int(reference.t.shape[0])
        if self.n <= 3 * PADLEN:
            raise ConfigError(f"a trial needs more than {3 * PADLEN} ticks for the Q-filter, got {self.n}")
        self.cutoff_hz = float(cutoff_hz)
        self.b, self.a = butter2(self.cutoff_hz, self.Ts)
        self.zi = np.ascontiguousarray(signal.lfilter_zi(self.b, self.a), dtype=float)
        self.y_ref = np.ascontiguousarray(reference.y_derivs(), dtype=float)
        self.z_ref = np.ascontiguousarray(reference.x_derivs(), dtype=float)
        # work buffers owned here so the compiled update never allocates
        self._work = np.empty(self.n + 2 * PADLEN)
        self._sig = np.empty((4, self.n))

    def _check(self, u, y, x_hat):
        u = np.ascontiguousarray(u, dtype=np.float64)
        y = np.ascontiguousarray(y, dtype=np.float64)
        x_hat = np.ascontiguousarray(x_hat, dtype=np.float64)
        if u.shape != (self.n,) or y.shape != (self.n,) or x_hat.shape != (self.n, 2):
            raise ShapeError(f"trial arrays must be u ({self.n},), y ({self.n},), x_hat ({self.n}, 2); "
                             f"got {u.shape}, {y.shape}, {x_hat.shape}")
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y)) and np.all(np.isfinite(x_hat))):
            raise NonFiniteError("trial arrays must be finite")
        return u, y, x_hat

    def update(self, trial) -> np.ndarray:
        """u_{i+1} (N,) [mA] from a stored trial (attributes current, torque_meas, x_hat)."""
        return self.update_arrays(trial.current, trial.torque_meas, trial.x_hat)


class ProposedLaw(_LawBase):
    """Paper eq. 6 with the Q-filtered measured torque and the observer estimate.

    u_{i+1} = u_i + sum_r G_{r,y} ey^(r) + G0x (z_d - x_hat1) + G1x ep + G2x ep',
    ey = Q(y_d - y_i), ep = Q(z_d' - f1(x_hat_i)) (C phi_i = f1(x_hat_i) since C g = 0).
    """

    name = "proposed"

    def __init__(self, params: ClutchParams, reference: Reference, Ts: float, gains: ProposedGains,
                 qfilter: QFilterSettings = QFilterSettings(), *, kernel: str = "f64"):
        super().__init__(params, reference, Ts, qfilter.cutoff_hz, kernel)
        self.gains = gains
        self._G = np.ascontiguousarray(gains.as_array(self.n))

    def update_arrays(self, u, y, x_hat) -> np.ndarray:
        u, y, x_hat = self._check(u, y, x_hat)
        if self.kernel == "oracle":
            return proposed_oracle(self.model, u, y, x_hat, self.y_ref, self.z_ref, self._G,
                                   self.cutoff_hz, self.Ts)
        if self.kernel == "q":
            return fixedpoint.proposed_update(self.params, u, y, x_hat, self.y_ref, self.z_ref,
                                                  self._G, self.cutoff_hz, self.Ts)
        from ilc_core.laws import _ilc
        out = np.empty(self.n)
        _ilc.proposed(self.params, u, y, x_hat, self.y_ref, self.z_ref, self._G, self.b, self.a, self.zi,
                      self.Ts, U_MIN, U_MAX, self._work, self._sig, out)
        return out

    def describe(self) -> dict:
        return {"name": self.name, "gains": self.gains.describe(), "q_cutoff_hz": self.cutoff_hz,
                "kernel": self.kernel}


class ConventionalLaw(_LawBase):
    """Ahn et al.: u_{i+1} = u_i + s0 e + s1 e' + s2(t) e'', e = Q(y_d - y_i),
    s2(t) = 1 / L_g L_f h(x_hat_i(t)) capped at s2_cap."""

    name = "conventional"

    def __init__(self, params: ClutchParams, reference: Reference, Ts: float,
                 settings: ConventionalSettings = ConventionalSettings(),
                 qfilter: QFilterSettings = QFilterSettings(), *, kernel: str = "f64"):
        super().__init__(params, reference, Ts, qfilter.cutoff_hz, kernel)
        if not settings.s2_cap > 0:
            raise ConfigError(f"conventional s2_cap must be > 0, got {settings.s2_cap!r}")
        self.settings = settings

    def update_arrays(self, u, y, x_hat) -> np.ndarray:
        u, y, x_hat = self._check(u, y, x_hat)
        s = self.settings
        if self.kernel == "oracle":
            return conventional_oracle(self.model, u, y, x_hat, self.y_ref, s.s0, s.s1, s.s2_cap,
                                       self.cutoff_hz, self.Ts)
        if self.kernel == "q":
            return fixedpoint.conventional_update(self.params, u, y, x_hat, self.y_ref, s.s0, s.s1,
                                                      s.s2_cap, self.cutoff_hz, self.Ts)
        from ilc_core.laws import _ilc
        out = np.empty(self.n)
        _ilc.conventional(self.params, u, y, x_hat, self.y_ref, s.s0, s.s1, s.s2_cap, self.b, self.a,
                          self.zi, self.Ts, U_MIN, U_MAX, self._work, self._sig, out)
        return out

    def describe(self) -> dict:
        s = self.settings
        return {"name": self.name, "gains": {"s0": s.s0, "s1": s.s1, "s2_cap": s.s2_cap},
                "q_cutoff_hz": self.cutoff_hz, "kernel": self.kernel}


class PleadLaw:
    """Model-free baseline: u_{i+1} = Q[u_i + L e_i(t + d)].

    kernel "f64" and "oracle" run the NumPy/SciPy update (`plead_update`),
    "q" the fixed-point C kernel the target runs (`fixedpoint.plead_update`)."""

    name = "plead"

    def __init__(self, reference: Reference, Ts: float, settings: PleadSettings = PleadSettings(), *,
                 kernel: str = "f64"):
        butter2(settings.cutoff_hz, Ts)  # validates the cutoff
        if settings.lead_ticks < 0:
            raise ConfigError(f"plead lead_ticks must be >= 0, got {settings.lead_ticks}")
        self.settings, self.Ts = settings, float(Ts)
        self.kernel = parse_kernel(kernel, KERNELS, ConfigError, "learning")
        self.y_ref0 = np.asarray(reference.torque, dtype=float)

    def update(self, trial) -> np.ndarray:
        return self.update_arrays(trial.current, trial.torque_meas)

    def update_arrays(self, u, y, x_hat=None) -> np.ndarray:
        u = np.asarray(u, dtype=float)
        y = np.asarray(y, dtype=float)
        if u.shape != self.y_ref0.shape or y.shape != self.y_ref0.shape:
            raise ShapeError(f"u and y must have shape {self.y_ref0.shape}, got {u.shape}, {y.shape}")
        if self.kernel == "q":
            s = self.settings
            return fixedpoint.plead_update(u, y, self.y_ref0, s.L, s.lead_ticks, s.cutoff_hz, self.Ts)
        return plead_update(u, y, self.y_ref0, self.settings, self.Ts)

    def describe(self) -> dict:
        return {"name": self.name, "gains": asdict(self.settings), "kernel": self.kernel}


def qfilter(x: np.ndarray, cutoff_hz: float, Ts: float, *, kernel: str = "f64") -> np.ndarray:
    """Zero-phase Q-filter of one signal (N,) -> (N,) (N > 27)."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    if x.ndim != 1 or x.shape[0] <= 3 * PADLEN:
        raise ShapeError(f"Q-filter input must be (N,) with N > {3 * PADLEN}, got {x.shape}")
    if kernel == "oracle":
        return qfilter_oracle(x, cutoff_hz, Ts)
    parse_kernel(kernel, (Kernel.F64, Kernel.ORACLE), ConfigError, "qfilter")
    from ilc_core.laws import _ilc
    b, a = butter2(cutoff_hz, Ts)
    zi = np.ascontiguousarray(signal.lfilter_zi(b, a), dtype=float)
    out = np.empty_like(x)
    _ilc.filtfilt(b, a, zi, x, np.empty(x.shape[0] + 2 * PADLEN), out)
    return out


def derivatives(s: np.ndarray, Ts: float, *, kernel: str = "f64") -> np.ndarray:
    """(3, N): s and its first two finite-difference derivatives (see module doc)."""
    s = np.ascontiguousarray(s, dtype=np.float64)
    if s.ndim != 1 or s.shape[0] < 3:
        raise ShapeError(f"derivatives need an (N,) signal with N >= 3, got {s.shape}")
    if kernel == "oracle":
        return derivatives_oracle(s, Ts)
    from ilc_core.laws import _ilc
    out = np.empty((3, s.shape[0]))
    _ilc.derivatives(s, Ts, out)
    return out
