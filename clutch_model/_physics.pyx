# cython: language_level=3
"""Compiled wet-clutch model (SPEC §2): the C kernels and thin cpdef wrappers.

The kernels are declared in `_physics.pxd`; `clutch_model.model` is the NumPy
reference implementation they are tested against.  Derivatives are analytic:

    dF_c/dx1  = K_F sqrt(pi/2) erfc(a) / (sigma N_c)
    d2F_c/dx1 = K_F exp(-a^2) / (sigma^2 N_c^2)
    dzbar/dx1 = -(1 + erf a) / (2 N_c)
    d2zbar/dx1 = exp(-a^2) / (sqrt(2 pi) sigma N_c^2)

with a = zeta / (sqrt(2) sigma), zeta = (x_pz0 - x1) / N_c.
"""
from libc.math cimport sqrt, exp, erf, erfc, fabs, log, M_PI

import numpy as np

cdef double SQRT_PI_2 = 1.2533141373155002512   # sqrt(pi/2)
cdef double SQRT_2PI = 2.5066282746310005024    # sqrt(2 pi)
cdef double SQRT_PI = 1.7724538509055160273
cdef double SQRT_2 = 1.4142135623730950488


cdef ClutchModel model_from_params(object p) except *:
    cdef ClutchModel m
    m.K_mag = p.K_mag; m.c_s = p.c_s; m.k_s = p.k_s; m.c_q = p.c_q
    m.r_n = p.r_n; m.rho = p.rho; m.P_s = p.P_s; m.A_p = p.A_p
    m.A_f = p.A_f; m.F_s = p.F_s; m.mu_f = p.mu_f; m.mu_v = p.mu_v
    m.N_c = p.N_c; m.R_eff = p.R_eff; m.R_o = p.R_o; m.R_i = p.R_i
    m.E = p.E; m.N_asp = p.N_asp; m.beta = p.beta; m.sigma = p.sigma
    m.A_s = p.A_s; m.x_s0 = p.x_s0; m.I_0 = p.I_0; m.x_pz0 = p.x_pz0
    m.dw = p.dw; m.P_t = p.P_t; m.k_g = p.k_g
    m.k_rs = p.k_rs; m.c_p = p.c_p; m.sq_factor = p.sq_factor
    m.C_Q = 4.0 * m.c_q * sqrt(m.r_n / m.rho)
    m.g = m.K_mag / m.c_s
    m.K_F = SQRT_PI_2 * m.E * m.N_asp * m.beta * m.sigma * m.A_f
    m.visc = m.mu_v * m.A_f * m.R_eff * m.dw
    cdef double ro2 = m.R_o * m.R_o, ri2 = m.R_i * m.R_i
    cdef double geo = ro2 * ro2 - ri2 * ri2 - (ro2 - ri2) * (ro2 - ri2) / log(m.R_o / m.R_i)
    m.sq_coef = m.k_g * 1.5 * M_PI * m.mu_v * geo / m.N_c
    return m


cdef inline double _a(const ClutchModel* m, double x1) noexcept nogil:
    return (m.x_pz0 - x1) / (m.N_c * SQRT_2 * m.sigma)


cdef double contact_force(const ClutchModel* m, double x1) noexcept nogil:
    # bracket exp(-a^2) - sqrt(pi) a erfc(a), computed directly: libm has no
    # erfcx, which SPEC §2 suggests.  For a > 0 both terms are ~exp(-a^2) and
    # their difference ~exp(-a^2)/(2a^2): the cancellation costs log10(2 a^2)
    # digits (< 3 before exp underflows); the erfcx form of the NumPy oracle
    # agrees to 6e-11 relative over 0..2 mm (tests/test_model.py: 1e-9).
    cdef double a = _a(m, x1)
    cdef double bracket = exp(-a * a) - SQRT_PI * a * erfc(a)
    if bracket < 0.0:
        bracket = 0.0
    return m.K_F * bracket


cdef double contact_force_d1(const ClutchModel* m, double x1) noexcept nogil:
    return m.K_F * SQRT_PI_2 * erfc(_a(m, x1)) / (m.sigma * m.N_c)


cdef double contact_force_d2(const ClutchModel* m, double x1) noexcept nogil:
    cdef double a = _a(m, x1)
    return m.K_F * exp(-a * a) / (m.sigma * m.sigma * m.N_c * m.N_c)


cdef double film_thickness(const ClutchModel* m, double x1) noexcept nogil:
    cdef double zeta = (m.x_pz0 - x1) / m.N_c
    cdef double a = zeta / (SQRT_2 * m.sigma)
    if a < 0.0:
        # (1 + erf a) = erfc(-a) avoids cancellation deep in the pack
        return 0.5 * zeta * erfc(-a) + m.sigma / SQRT_2PI * exp(-a * a)
    return 0.5 * zeta * (1.0 + erf(a)) + m.sigma / SQRT_2PI * exp(-a * a)


cdef double film_thickness_d1(const ClutchModel* m, double x1) noexcept nogil:
    return -0.5 * erfc(-_a(m, x1)) / m.N_c


cdef double film_thickness_d2(const ClutchModel* m, double x1) noexcept nogil:
    cdef double a = _a(m, x1)
    return exp(-a * a) / (SQRT_2PI * m.sigma * m.N_c * m.N_c)


cdef double torque(const ClutchModel* m, double x1) noexcept nogil:
    return m.R_eff * m.N_c * (m.mu_f * contact_force(m, x1) + m.visc / film_thickness(m, x1))


cdef double torque_d1(const ClutchModel* m, double x1) noexcept nogil:
    cdef double zb = film_thickness(m, x1)
    return m.R_eff * m.N_c * (m.mu_f * contact_force_d1(m, x1)
                              - m.visc * film_thickness_d1(m, x1) / (zb * zb))


cdef double torque_d2(const ClutchModel* m, double x1) noexcept nogil:
    cdef double zb = film_thickness(m, x1)
    cdef double d1 = film_thickness_d1(m, x1)
    cdef double d2 = film_thickness_d2(m, x1)
    return m.R_eff * m.N_c * (m.mu_f * contact_force_d2(m, x1)
                              - m.visc * (d2 / (zb * zb) - 2.0 * d1 * d1 / (zb * zb * zb)))


cdef double squeeze_damping(const ClutchModel* m, double x1) noexcept nogil:
    cdef double zb = film_thickness(m, x1)
    return m.sq_coef / (zb * zb * zb)


cdef double squeeze_damping_d1(const ClutchModel* m, double x1) noexcept nogil:
    cdef double zb = film_thickness(m, x1)
    return -3.0 * m.sq_coef * film_thickness_d1(m, x1) / (zb * zb * zb * zb)


cdef void piston_flow(const ClutchModel* m, double x1, double x2, Flow* out) noexcept nogil:
    """Massless piston: solve A_p v = Q(x2, P_p), A_p P_p = F0 + c v together.

    One physical root of v^2 +- B v - alpha^2 D = 0, written in the
    cancellation-free form v = 2 alpha^2 D / (B + sqrt(B^2 + 4 alpha^2 D)).
    Derivatives by implicit differentiation of that quadratic.
    """
    cdef double F0 = m.F_s + m.k_rs * x1 + contact_force(m, x1)
    cdef double dF0 = m.k_rs + contact_force_d1(m, x1)
    cdef double c = m.c_p + m.sq_factor * squeeze_damping(m, x1)
    cdef double dc = m.sq_factor * squeeze_damping_d1(m, x1)
    cdef double ax = fabs(x2)
    cdef double k = m.C_Q / m.A_p
    cdef double alpha2 = k * k * ax * ax * ax          # alpha^2
    cdef double dalpha2 = 3.0 * k * k * x2 * ax        # d(alpha^2)/dx2 (odd in x2)
    cdef double B = alpha2 * c / m.A_p
    cdef double dB1 = alpha2 * dc / m.A_p
    cdef double dB2 = dalpha2 * c / m.A_p
    cdef double D, dD1, s, v, den
    cdef double dv1 = 0.0, dv2 = 0.0
    if x2 >= 0.0:
        D = m.P_s - F0 / m.A_p
        dD1 = -dF0 / m.A_p
    else:
        D = F0 / m.A_p - m.P_t
        dD1 = dF0 / m.A_p
    if D <= 0.0 or alpha2 <= 0.0:
        v = 0.0
    else:
        s = sqrt(B * B + 4.0 * alpha2 * D)
        v = 2.0 * alpha2 * D / (B + s)
        if x2 >= 0.0:
            # v^2 + B v - alpha^2 D = 0
            den = 2.0 * v + B
            dv1 = (alpha2 * dD1 - v * dB1) / den
            dv2 = (D * dalpha2 - v * dB2) / den
        else:
            # v^2 - B v - alpha^2 D = 0 with v < 0
            v = -v
            den = 2.0 * v - B
            dv1 = (alpha2 * dD1 + v * dB1) / den
            dv2 = (D * dalpha2 + v * dB2) / den
    out.v = v
    out.dv_dx1 = dv1
    out.dv_dx2 = dv2
    if x2 < 0.0 and -c * v > 0.5 * F0:
        # draining against a stiff film: F0 + c v cancels; the flow equation
        # v = -alpha sqrt(P_p - P_t) gives the same P_p (and partials) without it
        out.P_p = m.P_t + v * v / alpha2
        out.dP_dx1 = 2.0 * v * dv1 / alpha2
        out.dP_dx2 = 2.0 * v * dv2 / alpha2 - v * v * dalpha2 / (alpha2 * alpha2)
    else:
        out.P_p = (F0 + c * v) / m.A_p
        out.dP_dx1 = (dF0 + dc * v + c * dv1) / m.A_p
        out.dP_dx2 = c * dv2 / m.A_p


cdef void flow_torque(const ClutchModel* m, double x1, double x2, double* v, double* P_p,
                      double* tau) noexcept nogil:
    """Piston velocity [m/s], chamber pressure [Pa] and torque h(x1) [N m].

    The algebra of `piston_flow` and `torque` without the partial derivatives,
    sharing one exp and one erfc between F_c, zbar, c_sq and h: the observer
    calls it every sub-step, and these transcendental calls are its per-tick
    cost (`clutch-ilc bench`, observer_step_ns).  The same stiff-drain guard as
    `piston_flow`; tests/clutch_model/test_model.py checks both against each
    other and the NumPy oracle, the stiff-drain regime included.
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
    if x2 < 0.0 and -c * vel > 0.5 * F0:
        P_p[0] = m.P_t + vel * vel / alpha2   # the stiff-drain guard of piston_flow
    else:
        P_p[0] = (F0 + c * vel) / m.A_p
    tau[0] = m.R_eff * m.N_c * (m.mu_f * F_c + m.visc / zb)


cdef double spool_drift(const ClutchModel* m, double x2, double P_p) noexcept nogil:
    """Drift of the massless spool, dx2/dt at u = 0 [m/s]."""
    return -(m.k_s * (x2 + m.x_s0) + m.A_s * P_p + m.K_mag * m.I_0) / m.c_s


# ---------------------------------------------------------------------------
# cpdef-style wrappers for tests and the Python layer (vectorised over x1).

def _map1(params, x1, int which):
    cdef ClutchModel m = model_from_params(params)
    cdef double[::1] xv = np.ascontiguousarray(np.atleast_1d(x1), dtype=np.float64).ravel()
    out = np.empty(xv.shape[0], dtype=np.float64)
    cdef double[::1] ov = out
    cdef Py_ssize_t i
    with nogil:
        for i in range(xv.shape[0]):
            if which == 0:
                ov[i] = contact_force(&m, xv[i])
            elif which == 1:
                ov[i] = contact_force_d1(&m, xv[i])
            elif which == 2:
                ov[i] = contact_force_d2(&m, xv[i])
            elif which == 3:
                ov[i] = film_thickness(&m, xv[i])
            elif which == 4:
                ov[i] = film_thickness_d1(&m, xv[i])
            elif which == 5:
                ov[i] = film_thickness_d2(&m, xv[i])
            elif which == 6:
                ov[i] = torque(&m, xv[i])
            elif which == 7:
                ov[i] = torque_d1(&m, xv[i])
            elif which == 8:
                ov[i] = torque_d2(&m, xv[i])
            elif which == 9:
                ov[i] = squeeze_damping(&m, xv[i])
            else:
                ov[i] = squeeze_damping_d1(&m, xv[i])
    return out.reshape(np.shape(x1)) if np.ndim(x1) else float(out[0])


FUNCS1 = {
    "contact_force": 0, "contact_force_d1": 1, "contact_force_d2": 2,
    "film_thickness": 3, "film_thickness_d1": 4, "film_thickness_d2": 5,
    "torque": 6, "torque_d1": 7, "torque_d2": 8,
    "squeeze_damping": 9, "squeeze_damping_d1": 10,
}


def eval1(params, str name, x1):
    """Evaluate a one-argument model function by name (see FUNCS1)."""
    return _map1(params, x1, FUNCS1[name])


def flow(params, x1, x2):
    """Piston flow solution: dict of arrays v, P_p, dv_dx1, dv_dx2, dP_dx1, dP_dx2."""
    cdef ClutchModel m = model_from_params(params)
    a1, a2 = np.broadcast_arrays(np.asarray(x1, dtype=np.float64), np.asarray(x2, dtype=np.float64))
    cdef double[::1] v1 = np.ascontiguousarray(a1).ravel()
    cdef double[::1] v2 = np.ascontiguousarray(a2).ravel()
    cdef Py_ssize_t n = v1.shape[0], i
    res = np.empty((6, n), dtype=np.float64)
    cdef double[:, ::1] r = res
    cdef Flow fl
    with nogil:
        for i in range(n):
            piston_flow(&m, v1[i], v2[i], &fl)
            r[0, i] = fl.v; r[1, i] = fl.P_p
            r[2, i] = fl.dv_dx1; r[3, i] = fl.dv_dx2
            r[4, i] = fl.dP_dx1; r[5, i] = fl.dP_dx2
    shape = a1.shape
    names = ("v", "P_p", "dv_dx1", "dv_dx2", "dP_dx1", "dP_dx2")
    return {k: res[j].reshape(shape) for j, k in enumerate(names)}


def flow_and_torque(params, x1, x2):
    """`flow_torque` vectorised: dict of arrays v, P_p, tau (the observer's per-tick values)."""
    cdef ClutchModel m = model_from_params(params)
    a1, a2 = np.broadcast_arrays(np.asarray(x1, dtype=np.float64), np.asarray(x2, dtype=np.float64))
    cdef double[::1] v1 = np.ascontiguousarray(a1).ravel()
    cdef double[::1] v2 = np.ascontiguousarray(a2).ravel()
    cdef Py_ssize_t n = v1.shape[0], i
    res = np.empty((3, n), dtype=np.float64)
    cdef double[:, ::1] r = res
    with nogil:
        for i in range(n):
            flow_torque(&m, v1[i], v2[i], &r[0, i], &r[1, i], &r[2, i])
    return {k: res[j].reshape(a1.shape) for j, k in enumerate(("v", "P_p", "tau"))}
