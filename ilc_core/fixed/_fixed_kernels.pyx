# cython: language_level=3
"""Fixed-point observer and learning-update kernels (declared in
`_fixed_kernels.pxd`), and the thin wrappers `ilc_core.fixed.fixedpoint` calls.

The algorithms are docs/algorithms.md §1-§3 step for step; the flow map is
the 1-D-table decomposition of `ilc_core.fixed.tables`; every Q-format is in
`ilc_core.fixed.tables.FORMATS` and docs/fixed_point.md.  The wrappers take int32
arrays that the Python layer has validated and sized; they only build the
C structs and release the GIL.
"""
from libc.stdint cimport int32_t, int64_t, uint64_t, INT32_MAX, INT32_MIN, INT64_MAX, INT64_MIN
from ilc_core.fixed._fixed cimport (sat32, sat64_add, rshift_round, mul_q, div_round64, isqrt64_round,
                              sqrt_q, lut1, sub_sat)

import numpy as np

cdef enum:
    PAD = 9          # filtfilt's padlen for one biquad (docs/algorithms.md §2.1)
    IDX_FRAC = 24    # fraction bits of the gain-table index


cdef int32_t shift_sat32(int64_t x, int sh) noexcept nogil:
    """sat32(round(x / 2^sh)) for sh >= 0, sat32(x 2^-sh) for sh < 0.
    Shifts beyond 63 give round(x / 2^63) (0 or -1... rounded: 0 or -1 only
    for |x| >= 2^62), i.e. the term is below one output LSB."""
    if sh >= 0:
        if sh > 63:
            sh = 63
        return sat32(rshift_round(x, sh))
    if sh < -31:
        sh = -31
    if x > (INT64_MAX >> (-sh)) or x < (INT64_MIN >> (-sh)):
        return INT32_MAX if x > 0 else INT32_MIN
    return sat32(x * ((<int64_t>1) << (-sh)))


cdef inline int32_t abs32(int32_t a) noexcept nogil:
    return sat32(-(<int64_t>a)) if a < 0 else a


cdef void q_flow(const QModel* m, int32_t x1, int32_t x2, QFlow* out) noexcept nogil:
    """Piston velocity v (Q30 m/s) and chamber pressure P_p (Q6 Pa) at
    x1, x2 (Q39 m): the decomposition of ilc_core.fixed.tables, all in integers."""
    cdef int32_t ax = abs32(x2)
    cdef bint supply = x2 >= 0
    cdef int32_t P_f = lut1(m.P_f, m.n, x1, 0, m.s)
    cdef int32_t T_sd, T_g, sq, p, w, phi, psi
    cdef int64_t D, r, s
    if supply:
        T_sd = lut1(m.T_sd_s, m.n, x1, 0, m.s)
        T_g = lut1(m.T_g_s, m.n, x1, 0, m.s)
        D = <int64_t>m.P_s - P_f
    else:
        T_sd = lut1(m.T_sd_e, m.n, x1, 0, m.s)
        T_g = lut1(m.T_g_e, m.n, x1, 0, m.s)
        D = <int64_t>P_f - m.P_t
    if D < 0:
        D = 0
    sq = sqrt_q(ax, 25)                          # sqrt(|x2| 2^64) = sqrt|x2| in Q32
    p = mul_q(ax, sq, 28)                        # Q39 * Q32 >> 28 = Q43 m^1.5
    w = sat32(rshift_round(<int64_t>T_sd * p, 31))          # Q18 * Q43 >> 31 = Q30 m/s
    r = rshift_round(<int64_t>T_g * p, 31)                  # Q8 * Q43 >> 31 = Q20
    if r > INT32_MAX:
        r = INT32_MAX
    s = <int64_t>isqrt64_round(<uint64_t>(r * r) + ((<uint64_t>4) << 40))   # Q20
    phi = sat32(div_round64((<int64_t>1) << 51, r + s))     # 2 / (r + s) in Q30
    psi = sat32(rshift_round(r * phi, 20))                  # r phi in Q30, < 1
    out.v = sat32(rshift_round(<int64_t>w * phi, 30))
    if not supply:
        out.v = -out.v
    if supply:
        out.P_p = sat32(<int64_t>P_f + rshift_round(D * psi, 30))
    else:
        out.P_p = sat32(<int64_t>P_f - rshift_round(D * psi, 30))
    out.sqrt_x2 = sq
    out.T_sd = T_sd
    out.phi = phi
    out.s = s


cdef int32_t q_dv_dx2(const QFlow* fl) noexcept nogil:
    """dv/dx2 = 3 T_sd sqrt|x2| phi^2 / sqrt(r^2 + 4)  in Q24 1/s (>= 0)."""
    cdef int32_t a = sat32(rshift_round(<int64_t>fl.T_sd * fl.sqrt_x2, 28))   # Q22
    a = sat32(rshift_round(<int64_t>a * fl.phi, 30))
    a = sat32(rshift_round(<int64_t>a * fl.phi, 30))
    return sat32(div_round64((<int64_t>3 * a) << 22, fl.s))                  # Q44 / Q20


cdef int32_t q_torque(const QModel* m, int32_t x1) noexcept nogil:
    return lut1(m.h, m.n, x1, 0, m.s)


cdef int32_t q_spool_drift(const QModel* m, int32_t x2, int32_t P_p) noexcept nogil:
    """dx2/dt at u = 0 in Q30 m/s: -(k_s/c_s x2 + A_s/c_s P_p + c0)."""
    cdef int64_t acc = (rshift_round(<int64_t>m.a22 * x2, 33)      # Q24 * Q39 >> 33
                        + rshift_round(<int64_t>m.bP * P_p, 28)    # Q52 * Q6 >> 28
                        + m.c0)
    return sat32(-acc)


cdef int32_t q_lg_lf_h(const QModel* m, int32_t x1, int32_t x2) noexcept nogil:
    """L_g L_f h = h'(x1) dv/dx2 g in Q8 N m/(mA s^2)."""
    cdef QFlow fl
    q_flow(m, x1, x2, &fl)
    cdef int32_t t = sat32(rshift_round(<int64_t>lut1(m.dh, m.n, x1, 0, m.s) * q_dv_dx2(&fl), 24))  # Q4
    return sat32(rshift_round(<int64_t>t * m.g, 36))                  # Q4 * Q40 >> 36 = Q8


cdef void q_gain_times(const QGain* K, int32_t x1, int32_t e, int32_t* k1e, int32_t* k2e) noexcept nogil:
    """K(x1) e in Q30 m/s for both columns; e in Q16 N m.

    Index as the float table (docs/algorithms.md §1.3): s = x1 (M-1)/x1_max
    in Q24, j = min(floor s, M-2), w = min(s - j, 1).  Each node's product
    K_j e is formed at its own exponent, then the two are interpolated, so
    the gain's dynamic range never meets a fixed Q-format.
    """
    cdef int64_t sidx = rshift_round(<int64_t>x1 * K.idx_scale, 39 + K.idx_q - IDX_FRAC)
    cdef int64_t j, f
    cdef int c
    cdef int32_t t0, t1
    cdef int32_t res[2]
    if sidx <= 0:
        j = 0
        f = 0
    else:
        j = sidx >> IDX_FRAC
        f = sidx - (j << IDX_FRAC)
        if j >= K.M - 1:
            j = K.M - 2
            f = (<int64_t>1) << IDX_FRAC
    for c in range(2):
        t0 = shift_sat32(<int64_t>K.mant[2 * j + c] * e, K.expo[2 * j + c] + 16 - 30)
        t1 = shift_sat32(<int64_t>K.mant[2 * j + 2 + c] * e, K.expo[2 * j + 2 + c] + 16 - 30)
        res[c] = sat32(t0 + rshift_round((<int64_t>t1 - t0) * f, IDX_FRAC))
    k1e[0] = res[0]
    k2e[0] = res[1]


cdef void q_observer_step(const QModel* m, const QGain* K, QObsState* st,
                          int32_t u, int32_t y) noexcept nogil:
    """One tick (docs/algorithms.md §1.1): u in Q16 mA, y in Q16 N m."""
    cdef QFlow fl
    cdef int32_t x1 = st.x1, x2 = st.x2, e, k1e, k2e, r1, r2
    cdef int64_t n1, n2
    cdef int i
    cdef int32_t gu = sat32(rshift_round(<int64_t>m.g * u, 26))      # Q40 * Q16 >> 26 = Q30
    for i in range(st.substeps):
        q_flow(m, x1, x2, &fl)
        e = sat32(<int64_t>y - q_torque(m, x1))
        q_gain_times(K, x1, e, &k1e, &k2e)
        r1 = sat32(<int64_t>fl.v + k1e)
        r2 = sat32(<int64_t>q_spool_drift(m, x2, fl.P_p) + gu + k2e)
        n1 = x1 + rshift_round(<int64_t>st.hstep * r1, 31)           # Q40 * Q30 >> 31 = Q39
        n2 = x2 + rshift_round(<int64_t>st.hstep * r2, 31)
        if n1 < 0:
            n1 = 0
        elif n1 > st.x1_max:
            n1 = st.x1_max
        if n2 < -st.x2_max:
            n2 = -st.x2_max
        elif n2 > st.x2_max:
            n2 = st.x2_max
        x1 = <int32_t>n1
        x2 = <int32_t>n2
    st.x1 = x1
    st.x2 = x2


cdef void q_observer_run(const QModel* m, const QGain* K, QObsState* st,
                         const int32_t* u, const int32_t* y, Py_ssize_t n,
                         int32_t* out) noexcept nogil:
    """n ticks; out (n, 2) row-major gets x_hat[k] before tick k's update."""
    cdef Py_ssize_t k
    for k in range(n):
        out[2 * k] = st.x1
        out[2 * k + 1] = st.x2
        q_observer_step(m, K, st, u[k], y[k])


cdef inline void _biquad_pass(int32_t* w, Py_ssize_t L, const int32_t* c, bint backward) noexcept nogil:
    """Direct form I, in place, coefficients Q30 (b0 b1 b2 a1 a2), int64
    accumulator with saturating adds: each product is exact (<= 2^62), but
    near Nyquist sum |coef| reaches ~7, so five full-scale products could
    pass 2^63; the saturating sum keeps the sign instead of wrapping.
    History = first sample: the DF1 steady state, equal to filtfilt's
    lfilter_zi scaling for a unit-DC-gain filter."""
    cdef Py_ssize_t i, idx
    cdef int32_t x0, x1h, x2h, y1h, y2h, yn
    cdef int64_t acc
    idx = L - 1 if backward else 0
    x1h = x2h = y1h = y2h = w[idx]
    for i in range(L):
        idx = L - 1 - i if backward else i
        x0 = w[idx]
        acc = <int64_t>c[0] * x0
        acc = sat64_add(acc, <int64_t>c[1] * x1h)
        acc = sat64_add(acc, <int64_t>c[2] * x2h)
        acc = sat64_add(acc, -(<int64_t>c[3] * y1h))
        acc = sat64_add(acc, -(<int64_t>c[4] * y2h))
        yn = sat32(rshift_round(acc, 30))
        x2h = x1h
        x1h = x0
        y2h = y1h
        y1h = yn
        w[idx] = yn


cdef void q_filtfilt(const int32_t* x, Py_ssize_t n, const int32_t* coef,
                     int32_t* work, int32_t* out) noexcept nogil:
    """Zero-phase Q-filter of docs/algorithms.md §2.1; n > PAD, work (n + 18).
    x and out may be the same buffer (x is copied to work first)."""
    cdef Py_ssize_t i, L = n + 2 * PAD
    for i in range(PAD):
        work[i] = sat32(2 * <int64_t>x[0] - x[PAD - i])
        work[n + PAD + i] = sat32(2 * <int64_t>x[n - 1] - x[n - 2 - i])
    for i in range(n):
        work[PAD + i] = x[i]
    _biquad_pass(work, L, coef, False)
    _biquad_pass(work, L, coef, True)
    for i in range(n):
        out[i] = work[PAD + i]


cdef void q_derivs(const int32_t* s, Py_ssize_t n, const QDeriv* c, int q_in, int q_d1,
                   int q_d2, int32_t* d1, int32_t* d2) noexcept nogil:
    """docs/algorithms.md §2.2 on s in Q(q_in): d1 in Q(q_d1), d2 in Q(q_d2).
    Differences are saturated to int32 before the 1/Ts multiply (a jump of
    more than the signal's range within one tick is outside the model)."""
    cdef Py_ssize_t k
    cdef int32_t dd
    for k in range(1, n - 1):
        dd = sat32(<int64_t>s[k + 1] - s[k - 1])
        d1[k] = shift_sat32(<int64_t>dd * c.inv_2ts, q_in + c.q_2ts - q_d1)
        dd = sat32(<int64_t>s[k + 1] - 2 * <int64_t>s[k] + s[k - 1])
        d2[k] = shift_sat32(<int64_t>dd * c.inv_ts2, q_in + c.q_ts2 - q_d2)
    d1[0] = shift_sat32(<int64_t>sat32(<int64_t>s[1] - s[0]) * c.inv_ts, q_in + c.q_ts - q_d1)
    d1[n - 1] = shift_sat32(<int64_t>sat32(<int64_t>s[n - 1] - s[n - 2]) * c.inv_ts, q_in + c.q_ts - q_d1)
    d2[0] = d2[1]
    d2[n - 1] = d2[n - 2]


cdef inline int32_t _clip(int64_t v, int32_t lo, int32_t hi) noexcept nogil:
    if v < lo:
        return lo
    if v > hi:
        return hi
    return <int32_t>v


cdef inline int64_t _term(int32_t gain, int32_t err, int sh) noexcept nogil:
    # gain * err, brought to Q16 mA; int32 range is ample for one term's mA
    return shift_sat32(<int64_t>gain * err, sh)


cdef void q_proposed(const QModel* m, Py_ssize_t n, const int32_t* u, const int32_t* y,
                     const int32_t* x_hat, const int32_t* y_ref, const int32_t* z_ref,
                     const int32_t* G, const int* G_sh, const int32_t* coef, const QDeriv* dc,
                     int32_t u_min, int32_t u_max, int32_t* work, int32_t* sig,
                     int32_t* out) noexcept nogil:
    """Paper eq. 6 on filtered errors (docs/algorithms.md §2.3, §3.1).

    u Q16 mA; y Q20 N m; x_hat (n, 2) Q39 m; y_ref rows Q20 / Q8 / Q4 (only
    y_d is read); z_ref rows Q39 / Q30 / Q20 (z_d, z_d' read); G (6, n)
    mantissas, G_sh[j] the shift that brings G_j * e_j to Q16 mA.
    sig (6, n) scratch: ey Q20, ey' Q8, ey'' Q4, ep Q30, ep' Q20, ep'' Q10.
    out (n,) Q16 mA, clipped to [u_min, u_max]."""
    cdef Py_ssize_t k
    cdef QFlow fl
    cdef int64_t du
    cdef int32_t* ey = sig
    cdef int32_t* ey1 = sig + n
    cdef int32_t* ey2 = sig + 2 * n
    cdef int32_t* ep = sig + 3 * n
    cdef int32_t* ep1 = sig + 4 * n
    cdef int32_t* ep2 = sig + 5 * n
    for k in range(n):
        ey[k] = sub_sat(y_ref[k], y[k])
        q_flow(m, x_hat[2 * k], x_hat[2 * k + 1], &fl)
        ep[k] = sub_sat(z_ref[n + k], fl.v)
    q_filtfilt(ey, n, coef, work, ey)
    q_derivs(ey, n, dc, 20, 8, 4, ey1, ey2)
    q_filtfilt(ep, n, coef, work, ep)
    q_derivs(ep, n, dc, 30, 20, 10, ep1, ep2)
    for k in range(n):
        du = _term(G[k], ey[k], G_sh[0])
        du = sat64_add(du, _term(G[n + k], ey1[k], G_sh[1]))
        du = sat64_add(du, _term(G[2 * n + k], ey2[k], G_sh[2]))
        du = sat64_add(du, _term(G[3 * n + k], sub_sat(z_ref[k], x_hat[2 * k]), G_sh[3]))
        du = sat64_add(du, _term(G[4 * n + k], ep[k], G_sh[4]))
        du = sat64_add(du, _term(G[5 * n + k], ep1[k], G_sh[5]))
        out[k] = _clip(<int64_t>u[k] + du, u_min, u_max)


cdef void q_conventional(const QModel* m, Py_ssize_t n, const int32_t* u, const int32_t* y,
                         const int32_t* x_hat, const int32_t* y_ref, int32_t s0, int s0_sh,
                         int32_t s1, int s1_sh, int32_t s2_cap, int q_s2, const int32_t* coef,
                         const QDeriv* dc, int32_t u_min, int32_t u_max, int32_t* work,
                         int32_t* sig, int32_t* out) noexcept nogil:
    """Ahn et al. on the filtered torque error (docs/algorithms.md §2.3, §3.2).  s2(t) = min(s2_cap, 1/LgLfh) in
    Q(q_s2) [mA/(N m/s^2)] (s2_cap where LgLfh <= 0); s0, s1 mantissas with
    the shifts to Q16 mA.  sig (6, n) scratch: ey, ey', ey'' as in
    q_proposed; row 3 receives s2(t)."""
    cdef Py_ssize_t k
    cdef int32_t lg, s2
    cdef int64_t du
    cdef int32_t* yf = sig
    cdef int32_t* yf1 = sig + n
    cdef int32_t* yf2 = sig + 2 * n
    cdef int32_t* s2t = sig + 3 * n
    for k in range(n):
        yf[k] = sub_sat(y_ref[k], y[k])
    q_filtfilt(yf, n, coef, work, yf)
    q_derivs(yf, n, dc, 20, 8, 4, yf1, yf2)
    for k in range(n):
        lg = q_lg_lf_h(m, x_hat[2 * k], x_hat[2 * k + 1])
        s2 = s2_cap
        if lg > 0:
            s2 = sat32(div_round64((<int64_t>1) << (q_s2 + 8), lg))
            if s2 > s2_cap:
                s2 = s2_cap
        s2t[k] = s2
        du = _term(s0, yf[k], s0_sh)
        du = sat64_add(du, _term(s1, yf1[k], s1_sh))
        du = sat64_add(du, _term(s2, yf2[k], q_s2 + 4 - 16))
        out[k] = _clip(<int64_t>u[k] + du, u_min, u_max)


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


def py_shift_sat32(x, int sh):
    return shift_sat32(<int64_t>x, sh)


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
