# Fixed-point kernels of the observer and the learning updates (kernel="q"):
# declarations of the portable C99 source the target compiles,
# ilc_core/csrc/q_kernels.h (Q-format of every field and argument there and in
# docs/fixed_point.md).  No kernel is implemented in Cython; _fixed_kernels.pyx
# only builds the C structs from validated NumPy buffers and releases the GIL.
from libc.stdint cimport int32_t, int64_t

cdef extern from "q_kernels.h" nogil:
    enum:
        Q_PAD
        Q_IDX_FRAC

    ctypedef struct QModel:
        const int32_t* h
        const int32_t* dh
        const int32_t* P_f
        const int32_t* T_sd_s
        const int32_t* T_sd_e
        const int32_t* T_g_s
        const int32_t* T_g_e
        Py_ssize_t n
        int s
        int32_t P_s, P_t
        int32_t a22
        int32_t bP
        int32_t c0
        int32_t g

    ctypedef struct QFlow:
        int32_t v
        int32_t P_p
        int32_t sqrt_x2
        int32_t T_sd
        int32_t phi
        int64_t s

    ctypedef struct QGain:
        const int32_t* mant
        const int32_t* expo
        Py_ssize_t M
        int32_t idx_scale
        int idx_q

    ctypedef struct QObsState:
        int32_t x1, x2
        int32_t hstep
        int32_t x1_max, x2_max
        int substeps

    ctypedef struct QDeriv:
        int32_t inv_2ts
        int32_t inv_ts
        int32_t inv_ts2
        int q_2ts, q_ts, q_ts2

    int32_t q_shift_sat32(int64_t x, int sh)
    void q_flow(const QModel* m, int32_t x1, int32_t x2, QFlow* out)
    int32_t q_dv_dx2(const QFlow* fl)
    int32_t q_torque(const QModel* m, int32_t x1)
    int32_t q_spool_drift(const QModel* m, int32_t x2, int32_t P_p)
    int32_t q_lg_lf_h(const QModel* m, int32_t x1, int32_t x2)
    void q_gain_times(const QGain* K, int32_t x1, int32_t e, int32_t* k1e, int32_t* k2e)
    void q_observer_step(const QModel* m, const QGain* K, QObsState* st, int32_t u, int32_t y)
    void q_observer_run(const QModel* m, const QGain* K, QObsState* st,
                        const int32_t* u, const int32_t* y, Py_ssize_t n, int32_t* out)
    void q_filtfilt(const int32_t* x, Py_ssize_t n, const int32_t* coef, int32_t* work, int32_t* out)
    void q_derivs(const int32_t* s, Py_ssize_t n, const QDeriv* c, int q_in, int q_d1, int q_d2,
                  int32_t* d1, int32_t* d2)
    void q_proposed(const QModel* m, Py_ssize_t n, const int32_t* u, const int32_t* y,
                    const int32_t* x_hat, const int32_t* y_ref, const int32_t* z_ref,
                    const int32_t* G, const int* G_sh, const int32_t* coef, const QDeriv* dc,
                    int32_t u_min, int32_t u_max, int32_t* work, int32_t* sig, int32_t* out)
    void q_conventional(const QModel* m, Py_ssize_t n, const int32_t* u, const int32_t* y,
                        const int32_t* x_hat, const int32_t* y_ref, int32_t s0, int s0_sh,
                        int32_t s1, int s1_sh, int32_t s2_cap, int q_s2, const int32_t* coef,
                        const QDeriv* dc, int32_t u_min, int32_t u_max, int32_t* work,
                        int32_t* sig, int32_t* out)
    void q_plead(Py_ssize_t n, const int32_t* u, const int32_t* y, const int32_t* y_ref, int32_t L,
                 int L_sh, Py_ssize_t lead, const int32_t* coef, int32_t u_min, int32_t u_max,
                 int32_t* work, int32_t* sig, int32_t* out)
