# C-level declarations of the norm-optimal learning update (SPEC §6,
# docs/algorithms.md §3.5).
#
# Contract: every kernel is `noexcept nogil` and allocation-free; the caller
# owns the buffers.  Per-tick arrays are C-contiguous, tick-major:
#   x_hat (n, 2) [m]; A (n, 2, 2); B (n, 2) [m/mA]; C (n,) [N m/m];
#   gain (n, 4): the feedback row K_k (3) and the feed-forward term of tick k;
#   beta (n,): the step of each tick (u+ = clip(u + beta du));
#   sqw (n,) or NULL: the square root of the error weight q_k (||e - G du||^2_Q).
# The lifted model is dx_{k+1} = A_k dx_k + B_k du_k, dy_k = C_k dx1_k, dx_0 = 0.
from clutch_model._physics cimport ClutchModel

cdef void linearise(const ClutchModel* m, Py_ssize_t n, const double* x_hat, double Ts, int substeps,
                    double* A, double* B, double* C) noexcept nogil
cdef void riccati_solve(Py_ssize_t n, const double* A, const double* B, const double* C,
                        const double* e, double w_u, double w_d, double* gain,
                        double* du) noexcept nogil
cdef void norm_optimal_update(const ClutchModel* m, Py_ssize_t n, const double* u, const double* y,
                              const double* x_hat, const double* y_ref, const double* b,
                              const double* a, const double* zi, double Ts, int substeps,
                              double w_u, double w_d, const double* sqw, const double* beta,
                              double u_min, double u_max, double* ext, double* work, double* du,
                              double* out) noexcept nogil
