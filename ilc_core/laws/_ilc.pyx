# cython: language_level=3
"""Compiled learning update (SPEC §6): Q-filter, derivatives, proposed and
conventional laws of docs/algorithms.md §2-3.

`ilc_core.laws.ilc` is the Python layer (validation, buffers, dispatch) and holds
the NumPy/SciPy oracle these kernels are tested against.
"""
from clutch_model._physics cimport ClutchModel, Flow, model_from_params, piston_flow, torque_d1


cdef void filtfilt2(const double* b, const double* a, const double* zi, const double* x,
                    Py_ssize_t n, double* ext, double* out) noexcept nogil:
    """scipy.signal.filtfilt(b, a, x) for a biquad, default odd padding (n > PADLEN)."""
    cdef Py_ssize_t i, total = n + 2 * PADLEN
    cdef double z0, z1, xi, yi
    for i in range(PADLEN):
        ext[i] = 2.0 * x[0] - x[PADLEN - i]
        ext[PADLEN + n + i] = 2.0 * x[n - 1] - x[n - 2 - i]
    for i in range(n):
        ext[PADLEN + i] = x[i]
    # forward pass, direct form II transposed, state zi * first sample
    z0 = zi[0] * ext[0]
    z1 = zi[1] * ext[0]
    for i in range(total):
        xi = ext[i]
        yi = b[0] * xi + z0
        z0 = b[1] * xi + z1 - a[1] * yi
        z1 = b[2] * xi - a[2] * yi
        ext[i] = yi
    # backward pass over the reversed output, state zi * its first sample
    z0 = zi[0] * ext[total - 1]
    z1 = zi[1] * ext[total - 1]
    for i in range(total - 1, -1, -1):
        xi = ext[i]
        yi = b[0] * xi + z0
        z0 = b[1] * xi + z1 - a[1] * yi
        z1 = b[2] * xi - a[2] * yi
        ext[i] = yi
    for i in range(n):
        out[i] = ext[PADLEN + i]


cdef inline double deriv1(const double* s, Py_ssize_t n, Py_ssize_t k, double Ts) noexcept nogil:
    # central inside, one-sided at the ends (np.gradient, edge_order=1)
    if k == 0:
        return (s[1] - s[0]) / Ts
    if k == n - 1:
        return (s[n - 1] - s[n - 2]) / Ts
    return (s[k + 1] - s[k - 1]) / (2.0 * Ts)


cdef inline double deriv2(const double* s, Py_ssize_t n, Py_ssize_t k, double Ts) noexcept nogil:
    # three-point stencil inside, end values copied from the neighbours
    if k == 0:
        k = 1
    elif k == n - 1:
        k = n - 2
    return (s[k + 1] - 2.0 * s[k] + s[k - 1]) / (Ts * Ts)


cdef void proposed_update(const ClutchModel* m, Py_ssize_t n, const double* u, const double* y,
                          const double* x_hat, const double* y_ref, const double* z_ref,
                          const double* G, const double* b, const double* a, const double* zi,
                          double Ts, double u_min, double u_max, double* ext, double* sig,
                          double* out) noexcept nogil:
    cdef double* raw = sig
    cdef double* ey = sig + n          # Q(y_d - y)
    cdef double* ep = sig + 2 * n      # Q(z_d' - C phi)
    cdef Py_ssize_t k
    cdef Flow fl
    cdef double du
    for k in range(n):
        raw[k] = y_ref[k] - y[k]
    filtfilt2(b, a, zi, raw, n, ext, ey)
    for k in range(n):
        piston_flow(m, x_hat[2 * k], x_hat[2 * k + 1], &fl)
        raw[k] = z_ref[n + k] - fl.v       # C phi = f1(x_hat): g has no x1 component
    filtfilt2(b, a, zi, raw, n, ext, ep)
    for k in range(n):
        du = (G[k] * ey[k]
              + G[n + k] * deriv1(ey, n, k, Ts)
              + G[2 * n + k] * deriv2(ey, n, k, Ts)
              + G[3 * n + k] * (z_ref[k] - x_hat[2 * k])
              + G[4 * n + k] * ep[k]
              + G[5 * n + k] * deriv1(ep, n, k, Ts))
        out[k] = clip(u[k] + du, u_min, u_max)


cdef void conventional_update(const ClutchModel* m, Py_ssize_t n, const double* u, const double* y,
                              const double* x_hat, const double* y_ref, double s0, double s1,
                              double s2_cap, const double* b, const double* a, const double* zi,
                              double Ts, double u_min, double u_max, double* ext, double* sig,
                              double* out) noexcept nogil:
    cdef double* raw = sig
    cdef double* ey = sig + n          # Q(y_d - y)
    cdef Py_ssize_t k
    cdef Flow fl
    cdef double lglfh, s2, du
    for k in range(n):
        raw[k] = y_ref[k] - y[k]
    filtfilt2(b, a, zi, raw, n, ext, ey)
    for k in range(n):
        piston_flow(m, x_hat[2 * k], x_hat[2 * k + 1], &fl)
        lglfh = torque_d1(m, x_hat[2 * k]) * fl.dv_dx2 * m.g
        s2 = 1.0 / lglfh if lglfh * s2_cap > 1.0 else s2_cap
        du = s0 * ey[k] + s1 * deriv1(ey, n, k, Ts) + s2 * deriv2(ey, n, k, Ts)
        out[k] = clip(u[k] + du, u_min, u_max)


# ---------------------------------------------------------------------------
# thin wrappers (the Python layer has validated shapes, dtypes and contiguity)

def filtfilt(const double[::1] b, const double[::1] a, const double[::1] zi, const double[::1] x,
             double[::1] ext, double[::1] out):
    cdef Py_ssize_t n = x.shape[0]
    if n <= PADLEN or ext.shape[0] < n + 2 * PADLEN or out.shape[0] != n:
        raise ValueError("filtfilt needs n > 9, ext (n + 18,), out (n,)")
    with nogil:
        filtfilt2(&b[0], &a[0], &zi[0], &x[0], n, &ext[0], &out[0])


def derivatives(const double[::1] s, double Ts, double[:, ::1] out):
    cdef Py_ssize_t k, n = s.shape[0]
    if n < 3 or out.shape[0] != 3 or out.shape[1] != n:
        raise ValueError("derivatives needs s (n >= 3,), out (3, n)")
    with nogil:
        for k in range(n):
            out[0, k] = s[k]
            out[1, k] = deriv1(&s[0], n, k, Ts)
            out[2, k] = deriv2(&s[0], n, k, Ts)


def _check(Py_ssize_t n, x_hat, ref, ext, sig, out):
    if x_hat.shape[0] != n or x_hat.shape[1] != 2 or ref.shape[0] != 3 or ref.shape[1] != n:
        raise ValueError("x_hat must be (n, 2), references (3, n)")
    if n <= PADLEN or ext.shape[0] < n + 2 * PADLEN or sig.shape[0] * sig.shape[1] < 3 * n \
            or out.shape[0] != n:
        raise ValueError("buffers: ext (n + 18,), sig >= 3 n doubles, out (n,)")


def proposed(params, const double[::1] u, const double[::1] y, const double[:, ::1] x_hat,
             const double[:, ::1] y_ref, const double[:, ::1] z_ref, const double[:, ::1] G,
             const double[::1] b, const double[::1] a, const double[::1] zi, double Ts,
             double u_min, double u_max, double[::1] ext, double[:, ::1] sig, double[::1] out):
    cdef Py_ssize_t n = u.shape[0]
    _check(n, x_hat, y_ref, ext, sig, out)
    if y.shape[0] != n or z_ref.shape[0] != 3 or z_ref.shape[1] != n or G.shape[0] != 6 \
            or G.shape[1] != n:
        raise ValueError("y (n,), z_ref (3, n), G (6, n)")
    cdef ClutchModel m = model_from_params(params)
    with nogil:
        proposed_update(&m, n, &u[0], &y[0], &x_hat[0, 0], &y_ref[0, 0], &z_ref[0, 0], &G[0, 0],
                        &b[0], &a[0], &zi[0], Ts, u_min, u_max, &ext[0], &sig[0, 0], &out[0])


def conventional(params, const double[::1] u, const double[::1] y, const double[:, ::1] x_hat,
                 const double[:, ::1] y_ref, double s0, double s1, double s2_cap,
                 const double[::1] b, const double[::1] a, const double[::1] zi, double Ts,
                 double u_min, double u_max, double[::1] ext, double[:, ::1] sig, double[::1] out):
    cdef Py_ssize_t n = u.shape[0]
    _check(n, x_hat, y_ref, ext, sig, out)
    if y.shape[0] != n:
        raise ValueError("y must be (n,)")
    cdef ClutchModel m = model_from_params(params)
    with nogil:
        conventional_update(&m, n, &u[0], &y[0], &x_hat[0, 0], &y_ref[0, 0], s0, s1, s2_cap,
                            &b[0], &a[0], &zi[0], Ts, u_min, u_max, &ext[0], &sig[0, 0], &out[0])
