"""Learning-gain design of paper §3.1 and the convergence factor rho of §3.

The nominal model has the structure of the §3.1 example (x1' = f1(x1, x2),
x2' = f2 + g u, y = h(x1), C = (1, 0)); f1 also depends on x1 here (contact
force, squeeze film), which the example's formulas ignore: we evaluate
d f1/d x2 at the full state.

Operating range: a state trajectory x(t_k), k = 0..N-1 on the tick grid,
by default the desired trajectory of the reference (`trajectory.desired_trajectory`).
Along it (docs/algorithms.md §4):

    h1(t) = h'(x1),  h2(t) = |h''(x1)|,  f1(t) = |f1(x)|,  b(t) = d f1/d x2 (x) >= 0
    I(t)  = int_0^t b dtau           (trapezoid on the tick grid, I(0) = 0)
    a0(t) = h1(t) I(t) g T                            ~ d/du h
    a1(t) = (h2(t) f1(t) I(t) + h1(t) b(t)) g T        ~ d/du L_f h
    c(t)  = b(t) g                                     = C L_g f

T the trial length [s], g = K_mag / c_s.  The sup-norms of §3.1 are the
maxima over the ticks of the factors *separately* (the paper bounds the norm
of a product by the product of norms):

    G0y = 1 / (sup h1 sup I g T)
    G1y = 1 / ((sup h2 sup f1 sup I + sup h1 sup b) g T)
    G2x = 1 / (sup b g),        G2y = G0x = G1x = 0

and the convergence factor per tick is

    rho(t) = | 1 - G0y a0(t) - G1y a1(t) - G2y L_g L_f h(x(t)) - G2x c(t) |

(the d/du L_f^2 h part of the G2y term would need third derivatives of h and
is left out; with the default G2y = 0 it does not arise).  rho(0) = 1 for
any gains (x(0) is the fixed initial state: no input reaches y(0)), so the
maximum is reported over k >= 1.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ilc_core.errors import ShapeError
from ilc_core.laws.ilc import ProposedGains
from clutch_model.model import ClutchModel


@dataclass(frozen=True)
class JacobianBounds:
    """Factors of §3.1 along a trajectory: per-tick arrays (N,) and their sup-norms.

    Units: h1 [N m/m], h2 [N m/m^2], f1 [m/s], b [1/s], I [-], g [m/s per mA],
    T [s]; a0 [N m/mA], a1 [N m/s per mA], c [m/s^2 per mA].
    """

    t: np.ndarray
    h1: np.ndarray
    h2: np.ndarray
    f1: np.ndarray
    b: np.ndarray
    I: np.ndarray
    lglfh: np.ndarray
    g: float
    T: float

    @property
    def a0(self) -> np.ndarray:
        return self.h1 * self.I * self.g * self.T

    @property
    def a1(self) -> np.ndarray:
        return (self.h2 * self.f1 * self.I + self.h1 * self.b) * self.g * self.T

    @property
    def c(self) -> np.ndarray:
        return self.b * self.g

    def bound_G0y(self) -> float:
        return 1.0 / (self.h1.max() * self.I.max() * self.g * self.T)

    def bound_G1y(self) -> float:
        return 1.0 / ((self.h2.max() * self.f1.max() * self.I.max() + self.h1.max() * self.b.max())
                      * self.g * self.T)

    def bound_G2x(self) -> float:
        return 1.0 / (self.b.max() * self.g)

    def bound_G2y(self) -> float:
        """§3.1 second line, with the d/du L_f^2 h part left out: 1 / sup L_g L_f h."""
        return 1.0 / self.lglfh.max()

    def sup_norms(self) -> dict:
        return {"sup_h1": float(self.h1.max()), "sup_h2": float(self.h2.max()),
                "sup_f1": float(self.f1.max()), "sup_df1_dx2": float(self.b.max()),
                "sup_int_df1_dx2": float(self.I.max()), "g": self.g, "T": self.T}


def jacobian_bounds(model: ClutchModel, x: np.ndarray, Ts: float, T: float | None = None) -> JacobianBounds:
    """§3.1 factors along the state trajectory x (N, 2) [m] on the tick grid Ts [s].

    T defaults to the trial length N Ts.
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 2 or x.shape[1] != 2 or x.shape[0] < 2:
        raise ShapeError(f"state trajectory must have shape (N, 2), got {x.shape}")
    n = x.shape[0]
    T = n * Ts if T is None else float(T)
    fl = model.flow(x[:, 0], x[:, 1])
    b = np.abs(fl["dv_dx2"])
    I = np.concatenate([[0.0], np.cumsum(0.5 * (b[1:] + b[:-1]) * Ts)])
    return JacobianBounds(t=np.arange(n) * Ts, h1=np.abs(model.torque_d1(x[:, 0])),
                          h2=np.abs(model.torque_d2(x[:, 0])), f1=np.abs(fl["v"]), b=b, I=I,
                          lglfh=np.abs(model.lg_lf_h(x[:, 0], x[:, 1])), g=model.g, T=T)


def design_learning_gains(bounds: JacobianBounds, weights: tuple[float, float, float] = (1.0, 1.0, 1.0)
                          ) -> ProposedGains:
    """§3.1 gains: (G0y, G1y, G2x) = weights x their bounds, G2y = G0x = G1x = 0.

    weights (1, 1, 1) are the paper's literal choice (each gain at its bound).
    """
    w0, w1, w2 = weights
    return ProposedGains(G0y=float(w0 * bounds.bound_G0y()), G1y=float(w1 * bounds.bound_G1y()),
                         G2x=float(w2 * bounds.bound_G2x()))


@dataclass(frozen=True)
class RhoReport:
    """rho (N,) per tick; max over k >= 1, its tick index and time [s]; the terms (N,) each."""

    rho: np.ndarray
    max: float
    argmax: int
    t_max: float
    mean: float
    terms: dict

    def summary(self) -> dict:
        return {"rho_max": self.max, "rho_argmax": self.argmax, "rho_t_max_s": self.t_max,
                "rho_mean": self.mean, "rho_at_end": float(self.rho[-1])}


def convergence_factor(bounds: JacobianBounds, gains: ProposedGains) -> RhoReport:
    """rho(t) of paper §3 along the trajectory of `bounds` (module docstring)."""
    n = bounds.t.shape[0]
    G = gains.as_array(n)
    terms = {"G0y_a0": G[0] * bounds.a0, "G1y_a1": G[1] * bounds.a1,
             "G2y_lglfh": G[2] * bounds.lglfh, "G2x_c": G[5] * bounds.c}
    rho = np.abs(1.0 - sum(terms.values()))
    k = 1 + int(np.argmax(rho[1:]))
    return RhoReport(rho=rho, max=float(rho[k]), argmax=k, t_max=float(bounds.t[k]),
                     mean=float(rho[1:].mean()), terms=terms)


def check_gains(bounds: JacobianBounds, gains: ProposedGains, *, rel_tol: float = 1e-9) -> list[str]:
    """Violations of the §3.1 bounds and of rho < 1, one readable line each (empty: none).

    A gain equal to its bound is accepted (the paper's own choice, §3.1
    "we can choose"), within rel_tol; a negative gain is a violation (eq. 6
    asks for non-negative gains).  G0x, G1x have no §3.1 bound.
    """
    problems = []
    n = bounds.t.shape[0]
    G = gains.as_array(n)
    limits = {"G0y": bounds.bound_G0y(), "G1y": bounds.bound_G1y(), "G2y": bounds.bound_G2y(),
              "G2x": bounds.bound_G2x()}
    for j, name in enumerate(ProposedGains.ORDER):
        g_max = float(G[j].max())
        if float(G[j].min()) < 0:
            problems.append(f"{name} = {float(G[j].min()):.4g} is negative (eq. 6 needs non-negative gains)")
        if name in limits and g_max > limits[name] * (1 + rel_tol):
            problems.append(f"{name} = {g_max:.4g} exceeds its §3.1 bound {limits[name]:.4g}")
    rep = convergence_factor(bounds, gains)
    if rep.max >= 1.0:
        problems.append(f"rho = {rep.max:.4g} >= 1 at t = {rep.t_max:.3f} s (tick {rep.argmax})")
    return problems
