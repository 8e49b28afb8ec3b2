# cython: language_level=3
"""Compiled RK4 simulation of the nominal model as its own plant (`clutch_model.nominal_sim`).

x' = f(x) + (0, g) u with the current held over each tick, classical RK4 with
`substeps` sub-steps, after each sub-step x2 clamped to +-x2_max and x1 at 0
from below.  Row k of the output is the state at t_k (before u_k acts).
"""
from clutch_model._physics cimport ClutchModel, Flow, model_from_params, piston_flow, spool_drift


cdef inline void rhs(const ClutchModel* m, double x1, double x2, double u, double* d) noexcept nogil:
    cdef Flow fl
    piston_flow(m, x1, x2, &fl)
    d[0] = fl.v
    d[1] = spool_drift(m, x2, fl.P_p) + m.g * u


cdef void nominal_trial(const ClutchModel* m, const double* u, Py_ssize_t n, int substeps, double Ts,
                        double x2_max, double* states) noexcept nogil:
    cdef double h = Ts / substeps
    cdef double x1 = 0.0, x2 = 0.0
    cdef double k1[2]
    cdef double k2[2]
    cdef double k3[2]
    cdef double k4[2]
    cdef Py_ssize_t k
    cdef int j
    for k in range(n):
        states[2 * k] = x1
        states[2 * k + 1] = x2
        for j in range(substeps):
            rhs(m, x1, x2, u[k], k1)
            rhs(m, x1 + 0.5 * h * k1[0], x2 + 0.5 * h * k1[1], u[k], k2)
            rhs(m, x1 + 0.5 * h * k2[0], x2 + 0.5 * h * k2[1], u[k], k3)
            rhs(m, x1 + h * k3[0], x2 + h * k3[1], u[k], k4)
            x1 = x1 + h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
            x2 = x2 + h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
            if x1 < 0.0:
                x1 = 0.0
            if x2 < -x2_max:
                x2 = -x2_max
            elif x2 > x2_max:
                x2 = x2_max


def run_trial(params, const double[::1] u, int substeps, double Ts, double x2_max, double[:, ::1] out):
    """Fill out (N, 2) with the states at t_k for the input u (N,) [mA]."""
    cdef Py_ssize_t n = u.shape[0]
    if out.shape[0] != n or out.shape[1] != 2 or substeps < 1 or n < 1:
        raise ValueError("run_trial needs u (N >= 1,), out (N, 2), substeps >= 1")
    cdef ClutchModel m = model_from_params(params)
    with nogil:
        nominal_trial(&m, &u[0], n, substeps, Ts, x2_max, &out[0, 0])
