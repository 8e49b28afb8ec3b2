# cython: language_level=3
"""Compiled observer (SPEC §5): one tick of docs/algorithms.md §1.1.

`ilc_core.observer.observer` is the Python layer (validation, gain design, dispatch)
and holds the plain-Python oracle this kernel is tested against.
"""
from clutch_model._physics cimport ClutchModel, flow_torque, model_from_params

import numpy as np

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
        flow_torque(m, x1, x2, &f1, &P_p, &tau)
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
