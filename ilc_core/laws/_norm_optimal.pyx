# cython: language_level=3
"""Compiled norm-optimal learning update (SPEC §6, docs/algorithms.md §3.5).

After trial i the nominal model is linearised along the observer estimate
x_hat_i at the observer's own fixed step (`substeps` explicit-Euler steps of
Ts / substeps per tick, the current held):

    A_k = (I + h J_k)^n,  B_k = sum_{j<n} (I + h J_k)^j (0, h g),  C_k = h'(x_hat_1,k)

with J_k = df/dx at x_hat_i,k.  The update minimises

    ||e - G du||^2 + w_u ||du||^2 + w_d ||D du||^2

(G the lifted map of that model, dx_0 = 0; D the (N-1) x N first difference)
by the finite-horizon LQ tracking problem it is: state s_k = (dx_k, du_{k-1}),
the difference penalty a cross term, one backward Riccati sweep (3 x 3) and
one forward sweep, O(N).  `ilc_core.laws.norm_optimal` holds the Python layer and
the dense NumPy oracle this kernel is tested against.
"""
from ilc_core.laws._ilc cimport clip, filtfilt2
from clutch_model._physics cimport ClutchModel, Flow, model_from_params, piston_flow, torque_d1


cdef void linearise(const ClutchModel* m, Py_ssize_t n, const double* x_hat, double Ts, int substeps,
                    double* A, double* B, double* C) noexcept nogil:
    cdef Py_ssize_t k
    cdef int j
    cdef Flow fl
    cdef double h = Ts / substeps
    cdef double bg = h * m.g
    cdef double s00, s01, s10, s11, a00, a01, a10, a11, t00, t01, t10, t11, b0, b1, c0
    for k in range(n):
        piston_flow(m, x_hat[2 * k], x_hat[2 * k + 1], &fl)
        # one Euler sub-step of the linearised model: S = I + h J
        s00 = 1.0 + h * fl.dv_dx1
        s01 = h * fl.dv_dx2
        s10 = -h * m.A_s * fl.dP_dx1 / m.c_s
        s11 = 1.0 - h * (m.k_s + m.A_s * fl.dP_dx2) / m.c_s
        a00 = 1.0; a01 = 0.0; a10 = 0.0; a11 = 1.0
        b0 = 0.0; b1 = 0.0
        for j in range(substeps):
            # B <- S B + (0, h g); A <- S A
            c0 = s00 * b0 + s01 * b1
            b1 = s10 * b0 + s11 * b1 + bg
            b0 = c0
            t00 = s00 * a00 + s01 * a10
            t01 = s00 * a01 + s01 * a11
            t10 = s10 * a00 + s11 * a10
            t11 = s10 * a01 + s11 * a11
            a00 = t00; a01 = t01; a10 = t10; a11 = t11
        A[4 * k] = a00
        A[4 * k + 1] = a01
        A[4 * k + 2] = a10
        A[4 * k + 3] = a11
        B[2 * k] = b0
        B[2 * k + 1] = b1
        C[k] = torque_d1(m, x_hat[2 * k])


cdef void riccati_solve(Py_ssize_t n, const double* A, const double* B, const double* C,
                        const double* e, double w_u, double w_d, double* gain,
                        double* du) noexcept nogil:
    """du (n,) minimising sum_k (e_k - C_k dx1_k)^2 + w_u du_k^2 + w_d sum_{k>=1} (du_k - du_{k-1})^2.

    Augmented state s = (dx1, dx2, p), p = du_{k-1}:  s+ = F s + H du,
    F = [[A, 0], [0, 0]], H = (B, 1).  Stage cost s'Q s - 2 q's + R du^2 + 2 s'M du
    with Q = diag(C^2, 0, w_dk), q = (C e_k, 0, 0), M = (0, 0, -w_dk), R = w_u + w_dk,
    w_dk = w_d for k >= 1 (D has no row for k = 0).  Value V_k(s) = s'P_k s - 2 r_k's,
    V_n = 0; L = M + F'P H, S = R + H'P H:
        du_k = (H'r_{k+1} - L's_k) / S,
        P_k = Q + F'P F - L L'/S,   r_k = q + F'r - L (H'r)/S.
    """
    cdef double p00 = 0.0, p01 = 0.0, p02 = 0.0, p11 = 0.0, p12 = 0.0, p22 = 0.0
    cdef double r0 = 0.0, r1 = 0.0, r2 = 0.0
    cdef double a00, a01, a10, a11, b0, b1, c, wdk, S, Hr
    cdef double ph0, ph1, ph2, l0, l1, l2
    cdef double m00, m01, m11, n0, n1
    cdef Py_ssize_t k
    cdef double x0, x1, p, d
    for k in range(n - 1, -1, -1):
        a00 = A[4 * k]; a01 = A[4 * k + 1]; a10 = A[4 * k + 2]; a11 = A[4 * k + 3]
        b0 = B[2 * k]; b1 = B[2 * k + 1]
        c = C[k]
        wdk = w_d if k >= 1 else 0.0
        # P H
        ph0 = p00 * b0 + p01 * b1 + p02
        ph1 = p01 * b0 + p11 * b1 + p12
        ph2 = p02 * b0 + p12 * b1 + p22
        S = w_u + wdk + b0 * ph0 + b1 * ph1 + ph2
        Hr = b0 * r0 + b1 * r1 + r2
        # L = M + F'P H: F' keeps the A' rows, its third row is zero
        l0 = a00 * ph0 + a10 * ph1
        l1 = a01 * ph0 + a11 * ph1
        l2 = -wdk
        gain[4 * k] = l0 / S
        gain[4 * k + 1] = l1 / S
        gain[4 * k + 2] = l2 / S
        gain[4 * k + 3] = Hr / S
        # F'P F: A' P_xx A in the upper 2 x 2, zero elsewhere
        m00 = p00 * a00 + p01 * a10
        m01 = p00 * a01 + p01 * a11
        n0 = p01 * a00 + p11 * a10
        n1 = p01 * a01 + p11 * a11
        # (P_xx A) = [[m00, m01], [n0, n1]];  A' (P_xx A)
        x0 = a00 * m00 + a10 * n0          # (0, 0)
        x1 = a00 * m01 + a10 * n1          # (0, 1)
        m11 = a01 * m01 + a11 * n1         # (1, 1)
        # r_k = q + F'r - L Hr / S
        n0 = a00 * r0 + a10 * r1 + c * e[k] - l0 * Hr / S
        n1 = a01 * r0 + a11 * r1 - l1 * Hr / S
        r2 = -l2 * Hr / S
        r0 = n0
        r1 = n1
        p00 = c * c + x0 - l0 * l0 / S
        p01 = x1 - l0 * l1 / S
        p11 = m11 - l1 * l1 / S
        p02 = -l0 * l2 / S
        p12 = -l1 * l2 / S
        p22 = wdk - l2 * l2 / S
    # forward sweep from dx_0 = 0, du_{-1} = 0
    x0 = 0.0
    x1 = 0.0
    p = 0.0
    for k in range(n):
        d = gain[4 * k + 3] - (gain[4 * k] * x0 + gain[4 * k + 1] * x1 + gain[4 * k + 2] * p)
        du[k] = d
        a00 = A[4 * k]; a01 = A[4 * k + 1]; a10 = A[4 * k + 2]; a11 = A[4 * k + 3]
        n0 = a00 * x0 + a01 * x1 + B[2 * k] * d
        x1 = a10 * x0 + a11 * x1 + B[2 * k + 1] * d
        x0 = n0
        p = d


cdef void norm_optimal_update(const ClutchModel* m, Py_ssize_t n, const double* u, const double* y,
                              const double* x_hat, const double* y_ref, const double* b,
                              const double* a, const double* zi, double Ts, int substeps,
                              double w_u, double w_d, const double* sqw, const double* beta,
                              double u_min, double u_max, double* ext, double* work, double* du,
                              double* out) noexcept nogil:
    """u_{i+1} = clip(u_i + beta du) with a step per tick, beta (n,); work holds 12 n doubles
    (A 4n, B 2n, C n, e n, gain 4n); sqw (n,) the square root of the error weight q_k
    (rows of G and e scaled by it: ||e - G du||^2_Q) or NULL (unweighted, bit for bit)."""
    cdef double* A = work
    cdef double* B = work + 4 * n
    cdef double* C = work + 6 * n
    cdef double* e = work + 7 * n
    cdef double* gain = work + 8 * n
    cdef Py_ssize_t k
    for k in range(n):
        out[k] = y_ref[k] - y[k]
    filtfilt2(b, a, zi, out, n, ext, e)
    linearise(m, n, x_hat, Ts, substeps, A, B, C)
    if sqw != NULL:
        for k in range(n):
            e[k] = sqw[k] * e[k]
            C[k] = sqw[k] * C[k]
    riccati_solve(n, A, B, C, e, w_u, w_d, gain, du)
    for k in range(n):
        out[k] = clip(u[k] + beta[k] * du[k], u_min, u_max)


# ---------------------------------------------------------------------------
# thin wrappers (the Python layer has validated shapes, dtypes and contiguity)

def lifted_model(params, const double[:, ::1] x_hat, double Ts, int substeps, double[:, :, ::1] A,
                 double[:, ::1] B, double[::1] C):
    """Fill A (n, 2, 2), B (n, 2), C (n,) of the model linearised along x_hat (n, 2)."""
    cdef Py_ssize_t n = x_hat.shape[0]
    if x_hat.shape[1] != 2 or A.shape[0] != n or A.shape[1] != 2 or A.shape[2] != 2 \
            or B.shape[0] != n or B.shape[1] != 2 or C.shape[0] != n or substeps < 1 or n < 1:
        raise ValueError("lifted_model needs x_hat (n, 2), A (n, 2, 2), B (n, 2), C (n,), substeps >= 1")
    cdef ClutchModel m = model_from_params(params)
    with nogil:
        linearise(&m, n, &x_hat[0, 0], Ts, substeps, &A[0, 0, 0], &B[0, 0], &C[0])


def solve(const double[:, :, ::1] A, const double[:, ::1] B, const double[::1] C, const double[::1] e,
          double w_u, double w_d, double[:, ::1] gain, double[::1] du):
    """The minimiser du (n,) of the lifted problem for given A, B, C and e (n,)."""
    cdef Py_ssize_t n = e.shape[0]
    if n < 1 or A.shape[0] != n or B.shape[0] != n or C.shape[0] != n or gain.shape[0] != n \
            or gain.shape[1] != 4 or du.shape[0] != n:
        raise ValueError("solve needs A (n, 2, 2), B (n, 2), C (n,), e (n,), gain (n, 4), du (n,)")
    if not w_u > 0 or not w_d >= 0:
        raise ValueError("solve needs w_u > 0, w_d >= 0")
    with nogil:
        riccati_solve(n, &A[0, 0, 0], &B[0, 0], &C[0], &e[0], w_u, w_d, &gain[0, 0], &du[0])


def update(params, const double[::1] u, const double[::1] y, const double[:, ::1] x_hat,
           const double[::1] y_ref, const double[::1] b, const double[::1] a, const double[::1] zi,
           double Ts, int substeps, double w_u, double w_d, const double[::1] beta, double u_min,
           double u_max, double[::1] ext, double[::1] work, double[::1] du, double[::1] out,
           const double[::1] sqw=None):
    """u_{i+1} (into out) from one stored trial; beta (n,) the step per tick;
    buffers ext (n + 18,), work (12 n,), du (n,); sqw (n,) the square root of the
    error weight, or None (unweighted)."""
    cdef Py_ssize_t n = u.shape[0]
    if y.shape[0] != n or x_hat.shape[0] != n or x_hat.shape[1] != 2 or y_ref.shape[0] != n \
            or out.shape[0] != n or du.shape[0] != n or beta.shape[0] != n:
        raise ValueError("update needs u, y, y_ref, beta, du, out (n,) and x_hat (n, 2)")
    if n <= 9 or ext.shape[0] < n + 18 or work.shape[0] < 12 * n:
        raise ValueError("buffers: n > 9, ext (n + 18,), work (12 n,)")
    if not w_u > 0 or not w_d >= 0 or substeps < 1:
        raise ValueError("update needs w_u > 0, w_d >= 0, substeps >= 1")
    cdef const double* w = NULL
    if sqw is not None:
        if sqw.shape[0] != n:
            raise ValueError("sqw must be (n,)")
        w = &sqw[0]
    cdef ClutchModel m = model_from_params(params)
    with nogil:
        norm_optimal_update(&m, n, &u[0], &y[0], &x_hat[0, 0], &y_ref[0], &b[0], &a[0], &zi[0], Ts,
                            substeps, w_u, w_d, w, &beta[0], u_min, u_max, &ext[0], &work[0], &du[0],
                            &out[0])
