# cython: language_level=3
"""Compiled benchmark plant (SPEC §3): the 5-state clutch the simulated ECU integrates.

State X = (x_p, x_s, v_s, P_fb, tau_sens).  The piston is massless: its
velocity and the chamber pressure come from `clutch_model._physics.piston_flow`
evaluated with the plant's parameters (k_rs, c_p and the 1.3 x squeeze film
are part of that parameter set), so plant and controller share one algebra.
The spool has a mass, a flow (jet) force and sees the chamber pressure through
a lagging feedback orifice; the torque sensor is a first-order lag.

`firmware_sim.reference_plant` is the NumPy oracle of the same step;
`firmware_sim.plant` is the Python layer that validates inputs, owns the
buffers and draws the measurement noise.
"""
from libc.math cimport sqrt, fabs
from clutch_model._physics cimport ClutchModel, Flow, model_from_params, piston_flow, torque

import numpy as np


cdef PlantModel plant_model_from(object params, object settings, double Ts) except *:
    """Plant model from the plant's ClutchParams (mismatch already applied),
    the PlantSettings (unmodelled effects) and the control tick Ts [s]."""
    cdef PlantModel pm
    pm.m = model_from_params(params)
    pm.m_s = settings.m_s
    pm.k_ff = settings.k_ff
    pm.tau_fb = settings.tau_fb
    pm.tau_sens = settings.tau_sens
    pm.x_s_max = settings.x_s_max
    pm.substeps = settings.substeps
    pm.A_q_coef = 2.0 * sqrt(2.0 * pm.m.r_n)
    pm.dt = Ts / pm.substeps
    return pm


cdef void plant_derivative(const PlantModel* pm, const double* X, double current_ma,
                           double* dX) noexcept nogil:
    """dX/dt at state X under the current `current_ma` [mA]."""
    cdef const ClutchModel* m = &pm.m
    cdef Flow fl
    cdef double x_s = X[X_SPOOL]
    cdef double ax, dP, flow_force = 0.0
    piston_flow(m, X[X_PISTON], x_s, &fl)
    # flow force: zero at x_s = 0 (sign(0) = 0), pressure drop clipped at 0
    if x_s != 0.0:
        ax = fabs(x_s)
        if x_s > 0.0:
            dP = m.P_s - fl.P_p
        else:
            dP = fl.P_p - m.P_t
        if dP > 0.0:
            flow_force = pm.k_ff * pm.A_q_coef * ax * sqrt(ax) * dP
            if x_s < 0.0:
                flow_force = -flow_force
    dX[X_PISTON] = fl.v
    dX[X_SPOOL] = X[X_SPOOL_VEL]
    dX[X_SPOOL_VEL] = (m.K_mag * (current_ma - m.I_0) - m.k_s * (x_s + m.x_s0)
                       - m.c_s * X[X_SPOOL_VEL] - m.A_s * X[X_FEEDBACK] - flow_force) / pm.m_s
    dX[X_FEEDBACK] = (fl.P_p - X[X_FEEDBACK]) / pm.tau_fb
    dX[X_SENSOR] = (torque(m, X[X_PISTON]) - X[X_SENSOR]) / pm.tau_sens


cdef void plant_initial_state(const PlantModel* pm, double* X) noexcept nogil:
    """Start of every trial: piston and spool at rest at 0, feedback chamber
    drained (P_fb = 0, not P_p), sensor settled at h(0)."""
    X[X_PISTON] = 0.0
    X[X_SPOOL] = 0.0
    X[X_SPOOL_VEL] = 0.0
    X[X_FEEDBACK] = 0.0
    X[X_SENSOR] = torque(&pm.m, 0.0)


cdef void plant_end_stops(const PlantModel* pm, double* X) noexcept nogil:
    """Spool end stops (inclusive: at exactly +-x_s_max an outward velocity is
    zeroed) and the piston's stop at 0 (no velocity state to zero)."""
    if X[X_SPOOL] >= pm.x_s_max:
        X[X_SPOOL] = pm.x_s_max
        if X[X_SPOOL_VEL] > 0.0:
            X[X_SPOOL_VEL] = 0.0
    elif X[X_SPOOL] <= -pm.x_s_max:
        X[X_SPOOL] = -pm.x_s_max
        if X[X_SPOOL_VEL] < 0.0:
            X[X_SPOOL_VEL] = 0.0
    if X[X_PISTON] < 0.0:
        X[X_PISTON] = 0.0


cdef void plant_sample(const PlantModel* pm, const double* X, PlantSample* out) noexcept nogil:
    cdef Flow fl
    piston_flow(&pm.m, X[X_PISTON], X[X_SPOOL], &fl)
    out.torque_sensor = X[X_SENSOR]
    out.torque_true = torque(&pm.m, X[X_PISTON])
    out.piston_pos = X[X_PISTON]
    out.chamber_pressure = fl.P_p
    out.spool_pos = X[X_SPOOL]


cdef void plant_tick(const PlantModel* pm, double* X, double current_ma) noexcept nogil:
    """One control tick: `substeps` classical RK4 steps of dt, end stops after
    each step (never inside its stages)."""
    cdef double k1[N_STATE]
    cdef double k2[N_STATE]
    cdef double k3[N_STATE]
    cdef double k4[N_STATE]
    cdef double Y[N_STATE]
    cdef double dt = pm.dt, half = 0.5 * pm.dt, sixth = pm.dt / 6.0
    cdef int step, j
    for step in range(pm.substeps):
        plant_derivative(pm, X, current_ma, k1)
        for j in range(N_STATE):
            Y[j] = X[j] + half * k1[j]
        plant_derivative(pm, Y, current_ma, k2)
        for j in range(N_STATE):
            Y[j] = X[j] + half * k2[j]
        plant_derivative(pm, Y, current_ma, k3)
        for j in range(N_STATE):
            Y[j] = X[j] + dt * k3[j]
        plant_derivative(pm, Y, current_ma, k4)
        for j in range(N_STATE):
            X[j] = X[j] + sixth * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        plant_end_stops(pm, X)


cdef void plant_trial(const PlantModel* pm, double* X, const double* current,
                      const double* noise, Py_ssize_t n_ticks,
                      double* torque_meas, double* torque_true, double* piston_pos,
                      double* chamber_pressure, double* spool_pos) noexcept nogil:
    """n_ticks ticks from state X: sample at the start of tick k (measurement
    y_k = tau_sens(t_k) + noise[k]), then integrate the tick under current[k]."""
    cdef PlantSample s
    cdef Py_ssize_t k
    for k in range(n_ticks):
        plant_sample(pm, X, &s)
        torque_meas[k] = s.torque_sensor + noise[k]
        torque_true[k] = s.torque_true
        piston_pos[k] = s.piston_pos
        chamber_pressure[k] = s.chamber_pressure
        spool_pos[k] = s.spool_pos
        plant_tick(pm, X, current[k])


# ---------------------------------------------------------------------------
# Python-facing engine: the same interface as reference_plant.ReferencePlant.

cdef class CompiledPlant:
    """Plant state and model behind a thin Python interface.

    Parameters
    ----------
    params : ClutchParams
        The plant's parameter set (mismatch applied, see settings.plant_params).
    settings : PlantSettings
        Unmodelled effects: m_s, k_ff, tau_fb, sensor cutoff, end stop, substeps.
    Ts : float
        Control tick [s].
    """

    cdef PlantModel pm
    cdef double X[N_STATE]

    def __init__(self, params, settings, double Ts):
        self.pm = plant_model_from(params, settings, Ts)
        plant_initial_state(&self.pm, self.X)

    def reset_state(self):
        """Back to the initial state of a trial."""
        plant_initial_state(&self.pm, self.X)

    @property
    def state(self):
        """Copy of X = (x_p [m], x_s [m], v_s [m/s], P_fb [Pa], tau_sens [N m]), shape (5,)."""
        return np.array([self.X[j] for j in range(N_STATE)], dtype=np.float64)

    @state.setter
    def state(self, value):
        cdef double[::1] v = np.ascontiguousarray(value, dtype=np.float64).ravel()
        if v.shape[0] != N_STATE:
            raise ValueError(f"plant state needs {N_STATE} values, got {v.shape[0]}")
        for j in range(N_STATE):
            self.X[j] = v[j]

    def sample(self):
        """Signals at the current instant: (torque_sensor [N m], torque_true [N m],
        piston_pos [m], chamber_pressure [Pa], spool_pos [m])."""
        cdef PlantSample s
        plant_sample(&self.pm, self.X, &s)
        return (s.torque_sensor, s.torque_true, s.piston_pos, s.chamber_pressure, s.spool_pos)

    def tick(self, double current_ma):
        """Integrate one control tick under `current_ma` [mA] held."""
        with nogil:
            plant_tick(&self.pm, self.X, current_ma)

    def derivative(self, state, double current_ma):
        """dX/dt at `state` (shape (5,)) for tests; does not touch the plant's state."""
        cdef double[::1] v = np.ascontiguousarray(state, dtype=np.float64).ravel()
        cdef double dX[N_STATE]
        if v.shape[0] != N_STATE:
            raise ValueError(f"plant state needs {N_STATE} values, got {v.shape[0]}")
        plant_derivative(&self.pm, &v[0], current_ma, dX)
        return np.array([dX[j] for j in range(N_STATE)], dtype=np.float64)

    def end_stops(self, state):
        """The end-stop rule applied to `state` (shape (5,)), returned as a new
        array; for tests, does not touch the plant's state."""
        cdef double[::1] v = np.array(state, dtype=np.float64).ravel()
        if v.shape[0] != N_STATE:
            raise ValueError(f"plant state needs {N_STATE} values, got {v.shape[0]}")
        plant_end_stops(&self.pm, &v[0])
        return np.asarray(v)

    def run(self, const double[::1] current, const double[::1] noise,
            double[::1] torque_meas, double[::1] torque_true, double[::1] piston_pos,
            double[::1] chamber_pressure, double[::1] spool_pos):
        """len(current) ticks from the present state into the caller's buffers.

        The caller (firmware_sim.plant) guarantees every buffer has the length
        of `current` and is C-contiguous float64.
        """
        cdef Py_ssize_t n = current.shape[0]
        if (noise.shape[0] != n or torque_meas.shape[0] != n or torque_true.shape[0] != n
                or piston_pos.shape[0] != n or chamber_pressure.shape[0] != n
                or spool_pos.shape[0] != n):
            raise ValueError(f"every plant buffer needs {n} values")
        if n == 0:
            return
        with nogil:
            plant_trial(&self.pm, self.X, &current[0], &noise[0], n,
                        &torque_meas[0], &torque_true[0], &piston_pos[0],
                        &chamber_pressure[0], &spool_pos[0])
