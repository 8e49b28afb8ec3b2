"""The nominal model used as its own plant: a small RK4 simulator.

For tests and design checks without mismatch: the plant is exactly the model
the controller knows (SPEC §2), x' = f(x) + (0, g) u, integrated by classical
RK4 with `substeps` fixed sub-steps per tick, the current held over the tick,
after each sub-step x2 clamped to the valve travel and x1 at 0 from below
(the same end-stop rule as the benchmark plant, SPEC §3).

Sample k is taken at t_k, before the input u_k acts: y_k = h(x1(t_k)) (+ noise).
Trials start at x = (0, 0).  The record has the attribute names of the
benchmark plant's so the learning loop can drive either.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from clutch_model.kernels import Kernel, parse_kernel
from clutch_model.errors import ParameterError, ShapeError
from clutch_model.model import ClutchModel
from clutch_model.params import NOMINAL, SPOOL_TRAVEL, ClutchParams


@dataclass
class NominalTrialRecord:
    """Arrays of shape (N,): t [s], torque_meas / torque_true [N m],
    piston_pos / spool_pos [m], chamber_pressure [Pa], current [mA]."""

    t: np.ndarray
    current: np.ndarray
    torque_meas: np.ndarray
    torque_true: np.ndarray
    piston_pos: np.ndarray
    spool_pos: np.ndarray
    chamber_pressure: np.ndarray


class NominalPlant:
    """RK4 simulation of the nominal model.

    params : ClutchParams; Ts : tick [s]; substeps : RK4 sub-steps per tick;
    sigma_w : measurement-noise std [N m] (0: noise-free), truncated at
    +-3 sigma_w; seed : seed of the noise generator (reset by `reset`);
    kernel : "f64" (compiled `_nominal.pyx`) or "oracle" (NumPy, this module).
    """

    def __init__(self, params: ClutchParams = NOMINAL, Ts: float = 1e-3, *, substeps: int = 10,
                 sigma_w: float = 0.0, seed: int = 0, kernel: str = "f64"):
        kernel = parse_kernel(kernel, (Kernel.F64, Kernel.ORACLE), ParameterError, "nominal plant")
        if substeps < 1 or not Ts > 0:
            raise ParameterError(f"nominal plant needs substeps >= 1 and Ts > 0, got {substeps}, {Ts}")
        self.params, self.kernel = params, kernel
        self.model = ClutchModel(params)
        self.Ts, self.substeps, self.sigma_w, self.seed = float(Ts), int(substeps), float(sigma_w), seed
        self.reset()

    def reset(self) -> None:
        self.x = np.zeros(2)
        self._rng = np.random.default_rng(self.seed)

    def _rhs(self, x: np.ndarray, u: float) -> np.ndarray:
        f1, f2 = self.model.drift(x[0], x[1])
        return np.array([float(f1), float(f2) + self.model.g * u])

    def step(self, u: float) -> None:
        """Advance the state over one tick with the current u [mA] held."""
        h = self.Ts / self.substeps
        x = self.x
        for _ in range(self.substeps):
            k1 = self._rhs(x, u)
            k2 = self._rhs(x + 0.5 * h * k1, u)
            k3 = self._rhs(x + 0.5 * h * k2, u)
            k4 = self._rhs(x + h * k3, u)
            x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
            x[0] = max(x[0], 0.0)
            x[1] = min(max(x[1], -SPOOL_TRAVEL), SPOOL_TRAVEL)
        self.x = x

    def run_trial(self, current: np.ndarray) -> NominalTrialRecord:
        """Play one trial from x = 0; current (N,) [mA]."""
        u = np.asarray(current, dtype=float)
        if u.ndim != 1:
            raise ShapeError(f"current must have shape (N,), got {u.shape}")
        n = u.shape[0]
        self.x = np.zeros(2)
        xs = np.empty((n, 2))
        if self.kernel == "f64":
            from clutch_model import _nominal
            _nominal.run_trial(self.params, np.ascontiguousarray(u), self.substeps, self.Ts, SPOOL_TRAVEL, xs)
        else:
            for k in range(n):
                xs[k] = self.x
                self.step(float(u[k]))
        torque = self.model.torque(xs[:, 0])
        noise = np.zeros(n)
        if self.sigma_w > 0:
            noise = np.clip(self._rng.standard_normal(n), -3.0, 3.0) * self.sigma_w
        return NominalTrialRecord(
            t=np.arange(n) * self.Ts, current=u.copy(), torque_meas=torque + noise, torque_true=torque,
            piston_pos=xs[:, 0].copy(), spool_pos=xs[:, 1].copy(),
            chamber_pressure=self.model.flow(xs[:, 0], xs[:, 1])["P_p"])
