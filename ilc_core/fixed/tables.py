"""Fixed-point tables and constants of the nominal model (kernel="q").

Everything the FPU-less TCU needs is computed here, at design time, in
float64 from `clutch_model.model` and quantised to int32 with the Q-formats of
`FORMATS` (docs/fixed_point.md gives the reasoning per signal).  A value v
of a signal with fraction bits q is stored as round(v 2^q) (ties half up),
saturated to int32.

Tables are on one uniform x1 grid: node k at x1 = k 2^X1_SHIFT LSB of x1
(Q39 m), i.e. a step of 2^-19 m = 1.907 um, from 0 to at least x1_max.

Flow map (SPEC §2 quadratic) as a decomposition into 1-D tables of x1 and
closed-form integer arithmetic in x2, instead of a 2-D map:

    p   = |x2|^(3/2)                  (isqrt, exact to 1 LSB)
    w   = T_sd_b(x1) p,   T_sd_b = k sqrt(D_b)             undamped velocity
    r   = T_g_b(x1) p,    T_g_b  = k c / (A_p sqrt(D_b))   damping ratio
    phi = 2 / (r + sqrt(r^2 + 4)),    psi = r phi           both in [0, 1]
    v   = sgn(x2) w phi
    P_p = P_f(x1) + sgn(x2) D_b(x1) psi,   P_f = F0 / A_p

with k = C_Q / A_p and b the branch (supply for x2 >= 0: D = P_s - P_f;
exhaust: D = P_f - P_t; clamped at 0).  This is the model's root
v = 2 alpha^2 D / (B + sqrt(B^2 + 4 alpha^2 D)) divided through by
alpha sqrt(D): it needs no 2-D table (|x2|^(3/2) has an infinite
curvature at 0 that a bilinear map resolves badly), keeps P_p inside
[P_t, P_s] by construction (psi < 1) and the partial dv/dx2 follows in
closed form, dv/dx2 = 3 T_sd sqrt|x2| phi^2 / sqrt(r^2 + 4).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ilc_core.errors import ConfigError
from clutch_model.model import ClutchModel
from clutch_model.params import NOMINAL, ClutchParams

INT32_MAX = 2**31 - 1
INT32_MIN = -(2**31)


@dataclass(frozen=True)
class QFormat:
    """Signed int32 fixed-point format: physical value = stored / 2^q [unit]."""

    q: int
    unit: str
    meaning: str

    @property
    def lsb(self) -> float:
        return 2.0 ** -self.q

    @property
    def max(self) -> float:
        return INT32_MAX * 2.0 ** -self.q


#: Q-format of every fixed-point signal and table (docs/fixed_point.md).
FORMATS: dict[str, QFormat] = {
    "x1": QFormat(39, "m", "piston position (state, table abscissa)"),
    "x2": QFormat(39, "m", "spool position (state)"),
    "h": QFormat(16, "N m", "torque h(x1); also the measured torque y"),
    "dh": QFormat(4, "N m/m", "h'(x1)"),
    "F_c": QFormat(16, "N", "contact force F_c(x1)"),
    "zbar": QFormat(43, "m", "film thickness zbar(x1)"),
    "c_sq": QFormat(4, "N s/m", "squeeze-film damping c_sq(x1)"),
    "P": QFormat(6, "Pa", "pressures: P_f = F0/A_p, D_b, chamber pressure P_p"),
    "T_sd": QFormat(18, "m/s per m^1.5", "k sqrt(D_b(x1)), per branch"),
    "T_g": QFormat(8, "m^-1.5", "k c(x1) / (A_p sqrt(D_b(x1))), per branch"),
    "sqrt_x2": QFormat(32, "m^0.5", "sqrt|x2| (kernel intermediate)"),
    "p": QFormat(43, "m^1.5", "|x2|^1.5 (kernel intermediate)"),
    "r": QFormat(20, "1", "damping ratio r (int64 intermediate, capped at 2^31-1)"),
    "phi": QFormat(30, "1", "phi(r), psi(r) in [0, 1]"),
    "v": QFormat(30, "m/s", "state rates: v = dx1/dt, dx2/dt, observer corrections"),
    "u": QFormat(16, "mA", "solenoid current"),
    "t": QFormat(40, "s", "Euler step Ts / substeps"),
    "a22": QFormat(24, "1/s", "k_s / c_s"),
    "bP": QFormat(52, "m/(s Pa)", "A_s / c_s"),
    "g": QFormat(40, "m/(s mA)", "input gain K_mag / c_s"),
    "lglfh": QFormat(8, "N m/(mA s^2)", "L_g L_f h (int64 intermediate)"),
    "dy": QFormat(8, "N m/s", "first derivative of a filtered torque"),
    "ddy": QFormat(4, "N m/s^2", "second derivative of a filtered torque"),
    "dv": QFormat(20, "m/s^2", "derivative of the filtered model velocity"),
}

X1_SHIFT = 20           # grid step 2^20 LSB of Q39 = 2^-19 m = 1.907 um
X1_STEP = 2.0 ** (X1_SHIFT - FORMATS["x1"].q)


def quantize(value, fmt: str | int) -> np.ndarray:
    """round(value 2^q) half up, saturated to int32; value in physical units.

    Non-finite inputs saturate by sign (+inf, nan -> INT32_MAX)."""
    q = FORMATS[fmt].q if isinstance(fmt, str) else int(fmt)
    x = np.asarray(value, dtype=np.float64) * 2.0**q   # exact: power-of-two scaling
    with np.errstate(invalid="ignore"):
        x = np.where(np.isnan(x), np.inf, x)
        r = np.floor(np.clip(x, -2.0**62, 2.0**62) + 0.5)
    return np.clip(r, INT32_MIN, INT32_MAX).astype(np.int32)


def to_physical(stored, fmt: str | int) -> np.ndarray:
    q = FORMATS[fmt].q if isinstance(fmt, str) else int(fmt)
    return np.asarray(stored, dtype=np.float64) * 2.0**-q


def block_exponent(values, headroom_bits: int = 1) -> int:
    """Fraction bits q so that max|values| 2^q < 2^(31 - headroom_bits).

    The per-table "shift" of a block-floating-point table (gains): the
    largest |value| uses 30 bits with the default headroom.  All-zero -> 30.
    """
    m = float(np.max(np.abs(np.asarray(values, dtype=float)))) if np.size(values) else 0.0
    if m == 0.0 or not math.isfinite(m):
        return 30
    return int(math.floor(math.log2((2.0 ** (31 - headroom_bits) - 1) / m)))


@dataclass(frozen=True)
class ModelTables:
    """Quantised 1-D tables of the nominal model on the uniform x1 grid.

    Every table is (n,) int32, node k at x1 = k * X1_STEP [m]; the Q-format
    of table `name` is FORMATS[fmt] with fmt given by `TABLE_FORMATS`.
    Scalars are int32 in the format named next to them.
    """

    n: int
    x1_max: float                   # [m] grid covers [0, (n - 1) X1_STEP] >= x1_max
    h: np.ndarray                   # Q16 N m
    dh: np.ndarray                  # Q4 N m/m
    F_c: np.ndarray                 # Q16 N
    zbar: np.ndarray                # Q43 m
    c_sq: np.ndarray                # Q4 N s/m
    P_f: np.ndarray                 # Q6 Pa
    T_sd: np.ndarray                # (2, n) Q18: row 0 supply (x2 >= 0), row 1 exhaust
    T_g: np.ndarray                 # (2, n) Q8
    P_s: int                        # Q6 Pa
    P_t: int                        # Q6 Pa
    a22: int                        # Q24 1/s
    bP: int                         # Q52 m/(s Pa)
    c0: int                         # Q30 m/s: (k_s x_s0 + K_mag I_0) / c_s
    g: int                          # Q40 m/(s mA)
    float_tables: dict = field(repr=False, default_factory=dict)

    TABLE_FORMATS = {"h": "h", "dh": "dh", "F_c": "F_c", "zbar": "zbar", "c_sq": "c_sq",
                     "P_f": "P", "T_sd": "T_sd", "T_g": "T_g"}

    @property
    def shift(self) -> int:
        """Grid step 2^shift LSB of x1 (Q39)."""
        return X1_SHIFT

    @property
    def x1_grid(self) -> np.ndarray:
        """(n,) node positions [m]."""
        return np.arange(self.n) * X1_STEP


def _flow_tables(model: ClutchModel, x1: np.ndarray) -> dict[str, np.ndarray]:
    p = model.p
    k = model.C_Q / p.A_p
    F0 = p.F_s + p.k_rs * x1 + model.contact_force(x1)
    c = p.c_p + p.sq_factor * model.squeeze_damping(x1)
    P_f = F0 / p.A_p
    D = np.vstack([p.P_s - P_f, P_f - p.P_t])
    Dp = np.maximum(D, 0.0)
    sd = np.sqrt(Dp)
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        T_g = np.where(sd > 0.0, k * c / (p.A_p * sd), np.inf)   # D <= 0: v = 0, r irrelevant
    return {"P_f": P_f, "T_sd": k * sd, "T_g": T_g}


def build_model_tables(params: ClutchParams = NOMINAL, x1_max: float | None = None) -> ModelTables:
    """Tables of `params` on [0, x1_max] (default x_pz0 + 10 sigma N_c, the observer's clamp)."""
    if x1_max is None:
        x1_max = params.x_pz0 + 10.0 * params.sigma * params.N_c
    if not 0.0 < x1_max <= 0.9 * FORMATS["x1"].max:
        raise ConfigError(f"table x1_max = {x1_max!r} m outside (0, {0.9 * FORMATS['x1'].max:.4g}] m")
    n = int(math.ceil(x1_max / X1_STEP)) + 1
    model = ClutchModel(params)
    x1 = np.arange(n) * X1_STEP
    ft = {
        "h": model.torque(x1), "dh": model.torque_d1(x1), "F_c": model.contact_force(x1),
        "zbar": model.film_thickness(x1), "c_sq": model.squeeze_damping(x1),
    }
    ft.update(_flow_tables(model, x1))
    p = params
    q = {name: quantize(ft[name], fmt) for name, fmt in ModelTables.TABLE_FORMATS.items()}
    return ModelTables(
        n=n, x1_max=float(x1_max), **q,
        P_s=int(quantize(p.P_s, "P")), P_t=int(quantize(p.P_t, "P")),
        a22=int(quantize(p.k_s / p.c_s, "a22")), bP=int(quantize(p.A_s / p.c_s, "bP")),
        c0=int(quantize((p.k_s * p.x_s0 + p.K_mag * p.I_0) / p.c_s, "v")),
        g=int(quantize(p.g, "g")), float_tables=ft,
    )


@dataclass(frozen=True)
class GainTable:
    """Observer gain K(x1) resampled onto the model grid, block floating point.

    K : (2, n) int32, row 0 K_piston, row 1 K_spool; physical value
    K[j] / 2^q[j] [m/s per N m]; q : (2,) fraction bits per row.
    """

    K: np.ndarray
    q: tuple[int, int]


def quantize_observer_gains(gains, tables: ModelTables) -> GainTable:
    """Resample `ObserverGains` (float64, its own uniform grid) onto the model
    grid by its own linear interpolation, then quantise each row with a
    block exponent (max |K| uses 30 bits)."""
    x1 = tables.x1_grid
    src = np.linspace(0.0, gains.x1_max, gains.points)
    K = np.vstack([np.interp(x1, src, gains.table[:, j]) for j in range(2)])
    qs = tuple(block_exponent(K[j]) for j in range(2))
    return GainTable(K=np.vstack([quantize(K[j], qs[j]) for j in range(2)]), q=qs)


def table_errors(tables: ModelTables, params: ClutchParams = NOMINAL, oversample: int = 16,
                 x1_hi: float | None = None) -> dict:
    """Max abs error of each interpolated table vs the float model, on a grid
    `oversample` times finer than the table (nodes and between), over
    [0, x1_hi] (default the table's x1_max).  Returns {name: {"lsb": ..., "phys": ..., "unit": ...,
    "rel": max relative error where |value| > 1e-3 of its range,
    "saturated_above": first x1 [m] where the table saturates (or None)}}.
    Errors beyond a saturation point are not counted.
    """
    from ilc_core.fixed import _fixed

    model = ClutchModel(params)
    step = 2**X1_SHIFT // oversample
    xq = np.arange(0, (tables.n - 1) * 2**X1_SHIFT + 1, step, dtype=np.int64)
    xq = xq[xq * 2.0**-FORMATS["x1"].q <= (tables.x1_max if x1_hi is None else x1_hi)]
    xm = xq * 2.0**-FORMATS["x1"].q
    exact = {"h": model.torque(xm), "dh": model.torque_d1(xm), "F_c": model.contact_force(xm),
             "zbar": model.film_thickness(xm), "c_sq": model.squeeze_damping(xm)}
    fl = _flow_tables(model, xm)
    exact["P_f"] = fl["P_f"]
    for b, nm in ((0, "supply"), (1, "exhaust")):
        exact[f"T_sd_{nm}"] = fl["T_sd"][b]
        exact[f"T_g_{nm}"] = fl["T_g"][b]
    stored = {k: getattr(tables, k) for k in ("h", "dh", "F_c", "zbar", "c_sq", "P_f")}
    fmts = dict(ModelTables.TABLE_FORMATS)
    for b, nm in ((0, "supply"), (1, "exhaust")):
        stored[f"T_sd_{nm}"] = np.ascontiguousarray(tables.T_sd[b])
        stored[f"T_g_{nm}"] = np.ascontiguousarray(tables.T_g[b])
        fmts[f"T_sd_{nm}"] = "T_sd"
        fmts[f"T_g_{nm}"] = "T_g"
    out = {}
    for name, t in stored.items():
        f = FORMATS[fmts[name]]
        got = _fixed.py_lut1(np.ascontiguousarray(t), xq.astype(np.int32), 0, X1_SHIFT).astype(np.float64) * f.lsb
        ref = exact[name]
        sat = (np.abs(t.astype(np.int64)) >= INT32_MAX)
        sat_x = float(np.argmax(sat) * X1_STEP) if sat.any() else None
        valid = np.isfinite(ref) & (np.abs(ref) < f.max)
        if sat_x is not None:
            valid &= xm < sat_x - X1_STEP
        err = np.abs(got - ref)[valid]
        scale = np.max(np.abs(ref[valid])) if valid.any() else 1.0
        big = valid & (np.abs(ref) > 1e-3 * scale)
        rel = float(np.max(np.abs(got - ref)[big] / np.abs(ref[big]))) if big.any() else 0.0
        out[name] = {"phys": float(err.max()) if err.size else 0.0,
                     "lsb": float(err.max() / f.lsb) if err.size else 0.0,
                     "unit": f.unit, "rel": rel, "saturated_above": sat_x}
    return out
