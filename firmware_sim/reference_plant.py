"""Benchmark plant (SPEC §3) in plain Python/NumPy: the test oracle of `_plant.pyx`.

Same state, same right-hand side, same RK4 and end-stop order as the compiled
kernel, written for reading rather than speed (about a thousand times slower).
The clutch algebra (piston flow, torque) comes from `clutch_model.model.ClutchModel`
with the plant's parameters.

State X = (x_p [m], x_s [m], v_s [m/s], P_fb [Pa], tau_sens [N m]).
"""
from __future__ import annotations

import math

import numpy as np

from clutch_model.model import ClutchModel
from clutch_model.params import ClutchParams

from firmware_sim.settings import PlantSettings

N_STATE = 5


class ReferencePlant:
    """Oracle engine with the interface of `_plant.CompiledPlant`.

    Parameters
    ----------
    params : ClutchParams
        The plant's parameter set (mismatch applied, see settings.plant_params).
    settings : PlantSettings
        Unmodelled effects: m_s, k_ff, tau_fb, sensor cutoff, end stop, substeps.
    Ts : float
        Control tick [s].
    """

    def __init__(self, params: ClutchParams, settings: PlantSettings, Ts: float):
        self.model = ClutchModel(params)
        self.p = params
        self.s = settings
        self.dt = Ts / settings.substeps
        self.A_q_coef = 2.0 * math.sqrt(2.0 * params.r_n)
        self.X = self.initial_state()

    def initial_state(self) -> np.ndarray:
        """x_p = x_s = v_s = 0, feedback chamber drained (P_fb = 0), sensor at h(0); shape (5,)."""
        return np.array([0.0, 0.0, 0.0, 0.0, float(self.model.torque(0.0))])

    def reset_state(self) -> None:
        self.X = self.initial_state()

    @property
    def state(self) -> np.ndarray:
        return self.X.copy()

    @state.setter
    def state(self, value) -> None:
        value = np.asarray(value, dtype=np.float64).ravel()
        if value.shape != (N_STATE,):
            raise ValueError(f"plant state needs {N_STATE} values, got {value.size}")
        self.X = value.copy()

    def _flow(self, x_p: float, x_s: float) -> tuple[float, float]:
        fl = self.model.flow(x_p, x_s)
        return float(fl["v"]), float(fl["P_p"])

    def derivative(self, X, current_ma: float) -> np.ndarray:
        """dX/dt at state X (shape (5,)) under `current_ma` [mA]."""
        p, s = self.p, self.s
        x_p, x_s, v_s, P_fb, tau = (float(v) for v in X)
        v, P_p = self._flow(x_p, x_s)
        if x_s == 0.0:
            flow_force = 0.0  # sign(0) = 0
        else:
            dP = (p.P_s - P_p) if x_s > 0 else (P_p - p.P_t)
            A_q = self.A_q_coef * abs(x_s) ** 1.5
            flow_force = s.k_ff * A_q * max(dP, 0.0) * math.copysign(1.0, x_s)
        dv_s = (p.K_mag * (current_ma - p.I_0) - p.k_s * (x_s + p.x_s0) - p.c_s * v_s
                - p.A_s * P_fb - flow_force) / s.m_s
        return np.array([
            v,
            v_s,
            dv_s,
            (P_p - P_fb) / s.tau_fb,
            (float(self.model.torque(x_p)) - tau) / s.tau_sens,
        ])

    def end_stops(self, state) -> np.ndarray:
        """The end-stop rule applied to a copy of `state` (5,); for tests."""
        X = np.array(state, dtype=float).ravel()
        self._end_stops(X)
        return X

    def _end_stops(self, X: np.ndarray) -> None:
        x_max = self.s.x_s_max
        if X[1] >= x_max:
            X[1] = x_max
            X[2] = min(X[2], 0.0)
        elif X[1] <= -x_max:
            X[1] = -x_max
            X[2] = max(X[2], 0.0)
        X[0] = max(X[0], 0.0)

    def sample(self) -> tuple[float, float, float, float, float]:
        """(torque_sensor [N m], torque_true [N m], piston_pos [m], chamber_pressure [Pa], spool_pos [m])."""
        x_p, x_s = float(self.X[0]), float(self.X[1])
        _, P_p = self._flow(x_p, x_s)
        return (float(self.X[4]), float(self.model.torque(x_p)), x_p, P_p, x_s)

    def tick(self, current_ma: float) -> None:
        """One control tick: `substeps` classical RK4 steps, end stops after each."""
        X, dt, u = self.X, self.dt, float(current_ma)
        for _ in range(self.s.substeps):
            k1 = self.derivative(X, u)
            k2 = self.derivative(X + 0.5 * dt * k1, u)
            k3 = self.derivative(X + 0.5 * dt * k2, u)
            k4 = self.derivative(X + dt * k3, u)
            X = X + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            self._end_stops(X)
        self.X = X

    def run(self, current, noise, torque_meas, torque_true, piston_pos, chamber_pressure, spool_pos) -> None:
        """len(current) ticks from the present state into the given buffers (shape (N,) each)."""
        n = len(current)
        for k in range(n):
            y, h, x_p, P_p, x_s = self.sample()
            torque_meas[k] = y + noise[k]
            torque_true[k] = h
            piston_pos[k] = x_p
            chamber_pressure[k] = P_p
            spool_pos[k] = x_s
            self.tick(current[k])
