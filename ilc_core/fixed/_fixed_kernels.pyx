# cython: language_level=3
"""Thin wrappers over the fixed-point observer and learning-update kernels,
which are C99 in ilc_core/csrc/q_kernels.c (the source the target compiles,
declared in `_fixed_kernels.pxd`); `ilc_core.fixed.fixedpoint` calls them.

The algorithms are docs/algorithms.md §1-§3 step for step; the flow map is
the 1-D-table decomposition of `ilc_core.fixed.tables`; every Q-format is in
`ilc_core.fixed.tables.FORMATS` and docs/fixed_point.md.  The wrappers take int32
arrays that the Python layer has validated and sized; they only build the
C structs and release the GIL.
"""
from libc.stdint cimport int32_t, int64_t

import numpy as np

# ---------------------------------------------------------------------------
# Python-facing wrappers (validated by ilc_core.fixed.fixedpoint)

cdef class QTables:
    """Holds the int32 model tables and the C view of them (QModel)."""
    cdef QModel m
    cdef object _keep

    def __init__(self, tables):
        cdef int32_t[::1] h = np.ascontiguousarray(tables.h, dtype=np.int32)
        cdef int32_t[::1] dh = np.ascontiguousarray(tables.dh, dtype=np.int32)
        cdef int32_t[::1] pf = np.ascontiguousarray(tables.P_f, dtype=np.int32)
        cdef int32_t[::1] sds = np.ascontiguousarray(tables.T_sd[0], dtype=np.int32)
        cdef int32_t[::1] sde = np.ascontiguousarray(tables.T_sd[1], dtype=np.int32)
        cdef int32_t[::1] gs = np.ascontiguousarray(tables.T_g[0], dtype=np.int32)
        cdef int32_t[::1] ge = np.ascontiguousarray(tables.T_g[1], dtype=np.int32)
        n = h.shape[0]
        if not (dh.shape[0] == pf.shape[0] == sds.shape[0] == sde.shape[0] == gs.shape[0]
                == ge.shape[0] == n):
            raise ValueError("model tables must share one length")
        if n < 2:
            raise ValueError("model tables need at least 2 nodes")
        self._keep = (h, dh, pf, sds, sde, gs, ge)
        self.m.h = &h[0]; self.m.dh = &dh[0]; self.m.P_f = &pf[0]
        self.m.T_sd_s = &sds[0]; self.m.T_sd_e = &sde[0]
        self.m.T_g_s = &gs[0]; self.m.T_g_e = &ge[0]
        self.m.n = n
        self.m.s = tables.shift
        self.m.P_s = tables.P_s; self.m.P_t = tables.P_t
        self.m.a22 = tables.a22; self.m.bP = tables.bP
        self.m.c0 = tables.c0; self.m.g = tables.g

    def flow(self, const int32_t[::1] x1, const int32_t[::1] x2, int32_t[:, ::1] out):
        """out (5, N): v Q30, P_p Q6, dv/dx2 Q24, h Q16, L_g L_f h Q8."""
        cdef Py_ssize_t k
        cdef QFlow fl
        with nogil:
            for k in range(x1.shape[0]):
                q_flow(&self.m, x1[k], x2[k], &fl)
                out[0, k] = fl.v
                out[1, k] = fl.P_p
                out[2, k] = q_dv_dx2(&fl)
                out[3, k] = q_torque(&self.m, x1[k])
                out[4, k] = q_lg_lf_h(&self.m, x1[k], x2[k])

    def spool_drift(self, const int32_t[::1] x2, const int32_t[::1] P_p, int32_t[::1] out):
        cdef Py_ssize_t k
        with nogil:
            for k in range(x2.shape[0]):
                out[k] = q_spool_drift(&self.m, x2[k], P_p[k])

    def proposed(self, const int32_t[::1] u, const int32_t[::1] y, const int32_t[:, ::1] x_hat,
                 const int32_t[:, ::1] y_ref, const int32_t[:, ::1] z_ref, const int32_t[:, ::1] G,
                 const int[::1] G_sh, const int32_t[::1] coef, deriv, int32_t u_min, int32_t u_max,
                 int32_t[::1] work, int32_t[:, ::1] sig, int32_t[::1] out):
        cdef QDeriv dc = _deriv(deriv)
        with nogil:
            q_proposed(&self.m, u.shape[0], &u[0], &y[0], &x_hat[0, 0], &y_ref[0, 0], &z_ref[0, 0],
                       &G[0, 0], &G_sh[0], &coef[0], &dc, u_min, u_max, &work[0], &sig[0, 0], &out[0])

    def conventional(self, const int32_t[::1] u, const int32_t[::1] y, const int32_t[:, ::1] x_hat,
                     const int32_t[:, ::1] y_ref, int32_t s0, int s0_sh, int32_t s1, int s1_sh,
                     int32_t s2_cap, int q_s2, const int32_t[::1] coef, deriv, int32_t u_min,
                     int32_t u_max, int32_t[::1] work, int32_t[:, ::1] sig, int32_t[::1] out):
        cdef QDeriv dc = _deriv(deriv)
        with nogil:
            q_conventional(&self.m, u.shape[0], &u[0], &y[0], &x_hat[0, 0], &y_ref[0, 0],
                           s0, s0_sh, s1, s1_sh, s2_cap, q_s2, &coef[0], &dc, u_min, u_max,
                           &work[0], &sig[0, 0], &out[0])


cdef QDeriv _deriv(object d) except *:
    cdef QDeriv c
    c.inv_2ts, c.q_2ts = d[0]
    c.inv_ts, c.q_ts = d[1]
    c.inv_ts2, c.q_ts2 = d[2]
    return c


def filtfilt(const int32_t[::1] x, const int32_t[::1] coef, int32_t[::1] work, int32_t[::1] out):
    """Zero-phase biquad; x, out (N,), work (N + 18,), coef (5,) Q30."""
    with nogil:
        q_filtfilt(&x[0], x.shape[0], &coef[0], &work[0], &out[0])


def derivs(const int32_t[::1] s, deriv, int q_in, int q_d1, int q_d2, int32_t[::1] d1, int32_t[::1] d2):
    cdef QDeriv dc = _deriv(deriv)
    with nogil:
        q_derivs(&s[0], s.shape[0], &dc, q_in, q_d1, q_d2, &d1[0], &d2[0])


def plead(const int32_t[::1] u, const int32_t[::1] y, const int32_t[::1] y_ref, int32_t L, int L_sh,
          Py_ssize_t lead, const int32_t[::1] coef, int32_t u_min, int32_t u_max, int32_t[::1] work,
          int32_t[::1] sig, int32_t[::1] out):
    """P-type with lead; u, y, y_ref, sig, out (N,), work (N + 18,); out must not alias u."""
    with nogil:
        q_plead(u.shape[0], &u[0], &y[0], &y_ref[0], L, L_sh, lead, &coef[0], u_min, u_max, &work[0],
                &sig[0], &out[0])


def py_shift_sat32(x, int sh):
    return q_shift_sat32(<int64_t>x, sh)


cdef class QObserverKernel:
    """Fixed-point observer state plus the tables it reads (QModel, QGain)."""
    cdef QTables tables
    cdef QGain K
    cdef QObsState st
    cdef object _keep

    def __init__(self, QTables tables, mant, expo, int32_t idx_scale, int idx_q,
                 int32_t hstep, int32_t x1_max, int32_t x2_max, int substeps):
        cdef int32_t[:, ::1] mv = np.ascontiguousarray(mant, dtype=np.int32)
        cdef int32_t[:, ::1] ev = np.ascontiguousarray(expo, dtype=np.int32)
        if mv.shape[0] < 2 or mv.shape[1] != 2 or ev.shape[0] != mv.shape[0] or ev.shape[1] != 2:
            raise ValueError("gain mantissa/exponent tables must be (M >= 2, 2)")
        if substeps < 1:
            raise ValueError("substeps must be >= 1")
        self.tables = tables
        self._keep = (mv, ev)
        self.K.mant = &mv[0, 0]
        self.K.expo = &ev[0, 0]
        self.K.M = mv.shape[0]
        self.K.idx_scale = idx_scale
        self.K.idx_q = idx_q
        self.st.hstep = hstep
        self.st.x1_max = x1_max
        self.st.x2_max = x2_max
        self.st.substeps = substeps
        self.st.x1 = 0
        self.st.x2 = 0

    def reset(self, int32_t x1, int32_t x2):
        self.st.x1 = x1
        self.st.x2 = x2

    def state(self):
        return (self.st.x1, self.st.x2)

    def step(self, int32_t u, int32_t y):
        with nogil:
            q_observer_step(&self.tables.m, &self.K, &self.st, u, y)
        return (self.st.x1, self.st.x2)

    def gain_times(self, int32_t x1, int32_t e):
        """(K1 e, K2 e) in Q30 m/s at x1 (Q39) for the innovation e (Q16 N m)."""
        cdef int32_t k1e, k2e
        q_gain_times(&self.K, x1, e, &k1e, &k2e)
        return (k1e, k2e)

    def step_n(self, int32_t u, int32_t y, Py_ssize_t n):
        """n steps with the same inputs (benchmarks: no Python per step)."""
        cdef Py_ssize_t i
        with nogil:
            for i in range(n):
                q_observer_step(&self.tables.m, &self.K, &self.st, u, y)

    def run(self, const int32_t[::1] u, const int32_t[::1] y, int32_t[:, ::1] out):
        with nogil:
            q_observer_run(&self.tables.m, &self.K, &self.st, &u[0], &y[0], u.shape[0], &out[0, 0])
