# C-level declarations of the learning update (SPEC §6, docs/algorithms.md §2-3).
#
# Contract: every kernel is `noexcept nogil` and allocation-free; the caller
# owns the buffers: `ext` holds n + 2 * PADLEN doubles, `sig` 3 * n doubles.
# Arrays are C-contiguous: references (3, n) row-major (value, d/dt, d2/dt2),
# gains (6, n) in the order G0y, G1y, G2y, G0x, G1x, G2x, x_hat (n, 2).
from clutch_model._physics cimport ClutchModel

cdef enum:
    PADLEN = 9          # filtfilt's default 3 * max(len(a), len(b)) for a biquad

cdef inline double clip(double v, double lo, double hi) noexcept nogil:
    """v limited to [lo, hi] (the input limits of every update)."""
    if v < lo:
        return lo
    if v > hi:
        return hi
    return v

cdef void filtfilt2(const double* b, const double* a, const double* zi, const double* x,
                    Py_ssize_t n, double* ext, double* out) noexcept nogil
cdef double deriv1(const double* s, Py_ssize_t n, Py_ssize_t k, double Ts) noexcept nogil
cdef double deriv2(const double* s, Py_ssize_t n, Py_ssize_t k, double Ts) noexcept nogil
cdef void proposed_update(const ClutchModel* m, Py_ssize_t n, const double* u, const double* y,
                          const double* x_hat, const double* y_ref, const double* z_ref,
                          const double* G, const double* b, const double* a, const double* zi,
                          double Ts, double u_min, double u_max, double* ext, double* sig,
                          double* out) noexcept nogil
cdef void conventional_update(const ClutchModel* m, Py_ssize_t n, const double* u, const double* y,
                              const double* x_hat, const double* y_ref, double s0, double s1,
                              double s2_cap, const double* b, const double* a, const double* zi,
                              double Ts, double u_min, double u_max, double* ext, double* sig,
                              double* out) noexcept nogil
