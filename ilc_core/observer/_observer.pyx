# cython: language_level=3
"""Compiled observer (SPEC §5): one tick of docs/algorithms.md §1.1.

`ilc_core.observer.observer` is the Python layer (validation, gain design, dispatch)
and holds the plain-Python oracle this kernel is tested against.
"""
from libc.math cimport exp, erfc, fabs, sqrt

from clutch_model._physics cimport ClutchModel, model_from_params

import numpy as np

cdef double SQRT_PI = 1.7724538509055160273
cdef double SQRT_2 = 1.4142135623730950488
cdef double SQRT_2PI = 2.5066282746310005024


cdef inline void model_values(const ClutchModel* m, double x1, double x2, double* v, double* P_p,
                              double* tau) noexcept nogil:
    """Piston velocity [m/s], chamber pressure [Pa] and torque h(x1) [N m].

    The same algebra as `_physics.piston_flow` and `_physics.torque` (SPEC §2)
    without the partial derivatives, sharing one exp and one erfc between
    F_c, zbar, c_sq and h: the per-tick cost of the observer is these calls.
    """
    cdef double a = (m.x_pz0 - x1) / (m.N_c * SQRT_2 * m.sigma)
    cdef double zeta = (m.x_pz0 - x1) / m.N_c
    cdef double ea = exp(-a * a)
    cdef double ec = erfc(fabs(a))
    cdef double erfc_a, erfc_ma
    if a >= 0.0:
        erfc_a = ec
        erfc_ma = 2.0 - ec
    else:
        erfc_a = 2.0 - ec
        erfc_ma = ec
    cdef double bracket = ea - SQRT_PI * a * erfc_a
    if bracket < 0.0:
        bracket = 0.0
    cdef double F_c = m.K_F * bracket
    cdef double zb = 0.5 * zeta * erfc_ma + m.sigma / SQRT_2PI * ea
    cdef double F0 = m.F_s + m.k_rs * x1 + F_c
    cdef double c = m.c_p + m.sq_factor * m.sq_coef / (zb * zb * zb)
    cdef double ax = fabs(x2)
    cdef double k = m.C_Q / m.A_p
    cdef double alpha2 = k * k * ax * ax * ax
    cdef double B = alpha2 * c / m.A_p
    cdef double D, vel = 0.0
    if x2 >= 0.0:
        D = m.P_s - F0 / m.A_p
    else:
        D = F0 / m.A_p - m.P_t
    if D > 0.0 and alpha2 > 0.0:
        vel = 2.0 * alpha2 * D / (B + sqrt(B * B + 4.0 * alpha2 * D))
        if x2 < 0.0:
            vel = -vel
    v[0] = vel
    P_p[0] = (F0 + c * vel) / m.A_p
    tau[0] = m.R_eff * m.N_c * (m.mu_f * F_c + m.visc / zb)


cdef void gain_lookup(const ObserverModel* om, double x1, double* k1, double* k2) noexcept nogil:
    # uniform grid, linear interpolation, clamped at both ends (§1.3)
    cdef double s = x1 * om.inv_dx
    cdef Py_ssize_t j
    cdef double w
    if s <= 0.0:
        k1[0] = om.table[0]
        k2[0] = om.table[1]
        return
    j = <Py_ssize_t>s
    if j > om.points - 2:
        j = om.points - 2
    w = s - j
    if w > 1.0:
        w = 1.0
    k1[0] = (1.0 - w) * om.table[2 * j] + w * om.table[2 * j + 2]
    k2[0] = (1.0 - w) * om.table[2 * j + 1] + w * om.table[2 * j + 3]


cdef void observer_tick(const ObserverModel* om, double* x, double u, double y) noexcept nogil:
    cdef const ClutchModel* m = &om.m
    cdef double x1 = x[0], x2 = x[1]
    cdef double f1, f2, P_p, tau, k1, k2, innov
    cdef double gu = m.g * u - (m.k_s * m.x_s0 + m.K_mag * m.I_0) / m.c_s
    cdef int i
    for i in range(om.substeps):
        model_values(m, x1, x2, &f1, &P_p, &tau)
        # spool drift (SPEC §2), the constant part folded into gu
        f2 = -(m.k_s * x2 + m.A_s * P_p) / m.c_s
        gain_lookup(om, x1, &k1, &k2)
        innov = y - tau
        x1 = x1 + om.h * (f1 + k1 * innov)
        x2 = x2 + om.h * (f2 + gu + k2 * innov)
        if x1 < 0.0:
            x1 = 0.0
        elif x1 > om.x1_max:
            x1 = om.x1_max
        if x2 < -om.x2_max:
            x2 = -om.x2_max
        elif x2 > om.x2_max:
            x2 = om.x2_max
    x[0] = x1
    x[1] = x2


cdef class ObserverKernel:
    """Owns the model, a copy of the gain table and the state; thin wrappers for Python."""

    cdef ObserverModel om
    cdef double[:, ::1] _table
    cdef double x[2]

    def __init__(self, params, table, double x1_max, double x2_max, double Ts, int substeps):
        self._table = np.array(table, dtype=np.float64, order="C", copy=True)
        if self._table.shape[1] != 2 or self._table.shape[0] < 2:
            raise ValueError("gain table must have shape (M >= 2, 2)")
        if not (x1_max > 0 and x2_max > 0 and Ts > 0 and substeps >= 1):
            raise ValueError("x1_max, x2_max, Ts must be > 0 and substeps >= 1")
        self.om.m = model_from_params(params)
        self.om.table = &self._table[0, 0]
        self.om.points = self._table.shape[0]
        self.om.inv_dx = (self.om.points - 1) / x1_max
        self.om.x1_max = x1_max
        self.om.x2_max = x2_max
        self.om.h = Ts / substeps
        self.om.substeps = substeps
        self.x[0] = 0.0
        self.x[1] = 0.0

    def reset(self, double x1, double x2):
        self.x[0] = x1
        self.x[1] = x2

    def state(self):
        return (self.x[0], self.x[1])

    def step(self, double u, double y):
        observer_tick(&self.om, self.x, u, y)
        return (self.x[0], self.x[1])

    def run(self, const double[::1] u, const double[::1] y, double[:, ::1] out):
        """Rows out[k] = estimate at t_k, then one tick with (u[k], y[k]); shapes (N,), (N,), (N, 2)."""
        cdef Py_ssize_t k, n = u.shape[0]
        if y.shape[0] != n or out.shape[0] != n or out.shape[1] != 2:
            raise ValueError("run needs u (N,), y (N,), out (N, 2)")
        with nogil:
            for k in range(n):
                out[k, 0] = self.x[0]
                out[k, 1] = self.x[1]
                observer_tick(&self.om, self.x, u[k], y[k])

    def gain(self, double x1):
        cdef double k1, k2
        gain_lookup(&self.om, x1, &k1, &k2)
        return (k1, k2)
