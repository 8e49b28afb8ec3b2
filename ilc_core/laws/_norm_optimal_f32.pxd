# The float32 norm-optimal update the Cortex-M4F runs: declarations of
# ilc_core/csrc/f32_norm_optimal.h (contract and units there).
cdef extern from "f32_norm_optimal.h" nogil:
    enum:
        F32_NO_WORK_PER_TICK
        F32_PAD

    ctypedef struct F32Model:
        const float* F0
        const float* dF0
        const float* c
        const float* dc
        const float* dh
        Py_ssize_t n
        float inv_step, k2, inv_A_p, P_s, P_t, A_s_cs, k_s_cs, g

    void f32_linearise(const F32Model* m, Py_ssize_t n, const float* x_hat, float h, int substeps,
                       float* A, float* B, float* C)
    void f32_riccati_solve(Py_ssize_t n, const float* A, const float* B, const float* C, const float* e,
                           float w_u, float w_d, float* gain, float* du)
    void f32_filtfilt(const float* b, const float* a, const float* zi, const float* x, Py_ssize_t n,
                      float* ext, float* out)
    void f32_norm_optimal_update(const F32Model* m, Py_ssize_t n, const float* u, const float* y,
                                 const float* x_hat, const float* y_ref, const float* b, const float* a,
                                 const float* zi, float h, int substeps, float w_u, float w_d,
                                 const float* beta, float u_min, float u_max, float* ext, float* work,
                                 float* du, float* out)
    void f32_norm_optimal_update_w(const F32Model* m, Py_ssize_t n, const float* u, const float* y,
                                   const float* x_hat, const float* y_ref, const float* b, const float* a,
                                   const float* zi, float h, int substeps, float w_u, float w_d,
                                   const float* sqw, const float* beta, float u_min, float u_max,
                                   float* ext, float* work, float* du, float* out)
