# Fixed-point kernels of the observer and the learning update (kernel="q").
#
# Every value is an int32 in the Q-format named next to it (physical value =
# stored / 2^q; the table of formats is ilc_core.fixed.tables.FORMATS and
# docs/fixed_point.md).  Arithmetic as in _fixed.pxd: int64 products and
# sums, round half up, saturation on every narrowing.  The algorithms are
# the ones of docs/algorithms.md (§1 observer, §2 signal processing, §3 laws).
#
# Contract: `noexcept nogil`, no allocation, no exception; every buffer is
# owned and sized by the caller (ilc_core.fixed.fixedpoint checks the sizes).
from libc.stdint cimport int32_t, int64_t

# Nominal model tables on the uniform x1 grid: node k at x1 = k 2^s (Q39).
cdef struct QModel:
    const int32_t* h        # Q16 N m
    const int32_t* dh       # Q4 N m/m
    const int32_t* P_f      # Q6 Pa, F0 / A_p
    const int32_t* T_sd_s   # Q18, k sqrt(P_s - P_f), supply branch (x2 >= 0)
    const int32_t* T_sd_e   # Q18, k sqrt(P_f - P_t), exhaust branch
    const int32_t* T_g_s    # Q8, k c / (A_p sqrt D), supply
    const int32_t* T_g_e    # Q8, exhaust
    Py_ssize_t n
    int s                   # grid step 2^s LSB of x1
    int32_t P_s, P_t        # Q6 Pa
    int32_t a22             # Q24 1/s, k_s / c_s
    int32_t bP              # Q52 m/(s Pa), A_s / c_s
    int32_t c0              # Q30 m/s, (k_s x_s0 + K_mag I_0) / c_s
    int32_t g               # Q40 m/(s mA), K_mag / c_s

# Flow solution at one (x1, x2) and the intermediates dv/dx2 reuses.
cdef struct QFlow:
    int32_t v               # Q30 m/s
    int32_t P_p             # Q6 Pa
    int32_t sqrt_x2         # Q32 m^0.5, sqrt|x2|
    int32_t T_sd            # Q18, of the active branch
    int32_t phi             # Q30, 2 / (r + sqrt(r^2 + 4))
    int64_t s               # Q20, sqrt(r^2 + 4)

# Observer gain K(x1) on the float design's own grid (M nodes on [0, x1_max]),
# one mantissa and one exponent per entry (K = mant / 2^expo [m/s per N m]):
# the gain spans 27 decades, more than any single Q-format holds.
cdef struct QGain:
    const int32_t* mant     # (M, 2) row-major
    const int32_t* expo     # (M, 2) fraction bits
    Py_ssize_t M
    int32_t idx_scale       # (M - 1) / x1_max [1/m] in Q(idx_q)
    int idx_q

cdef struct QObsState:
    int32_t x1, x2          # Q39 m
    int32_t hstep           # Q40 s, Ts / substeps
    int32_t x1_max, x2_max  # Q39 m, clamp box
    int substeps

# 1/Ts constants of the derivative stencils, each with its fraction bits.
cdef struct QDeriv:
    int32_t inv_2ts         # 1 / (2 Ts) [1/s]
    int32_t inv_ts          # 1 / Ts [1/s]
    int32_t inv_ts2         # 1 / Ts^2 [1/s^2]
    int q_2ts, q_ts, q_ts2

cdef int32_t shift_sat32(int64_t x, int sh) noexcept nogil
cdef void q_flow(const QModel* m, int32_t x1, int32_t x2, QFlow* out) noexcept nogil
cdef int32_t q_dv_dx2(const QFlow* fl) noexcept nogil
cdef int32_t q_torque(const QModel* m, int32_t x1) noexcept nogil
cdef int32_t q_spool_drift(const QModel* m, int32_t x2, int32_t P_p) noexcept nogil
cdef int32_t q_lg_lf_h(const QModel* m, int32_t x1, int32_t x2) noexcept nogil
cdef void q_gain_times(const QGain* K, int32_t x1, int32_t e, int32_t* k1e, int32_t* k2e) noexcept nogil
cdef void q_observer_step(const QModel* m, const QGain* K, QObsState* st,
                          int32_t u, int32_t y) noexcept nogil
cdef void q_observer_run(const QModel* m, const QGain* K, QObsState* st,
                         const int32_t* u, const int32_t* y, Py_ssize_t n,
                         int32_t* out) noexcept nogil
cdef void q_filtfilt(const int32_t* x, Py_ssize_t n, const int32_t* coef,
                     int32_t* work, int32_t* out) noexcept nogil
cdef void q_derivs(const int32_t* s, Py_ssize_t n, const QDeriv* c, int q_in, int q_d1,
                   int q_d2, int32_t* d1, int32_t* d2) noexcept nogil
