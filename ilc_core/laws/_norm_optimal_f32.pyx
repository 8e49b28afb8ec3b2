# cython: language_level=3
"""Thin wrapper over the float32 norm-optimal kernel, C99 in
ilc_core/csrc/f32_norm_optimal.c (the source the target compiles, declared
in `_norm_optimal_f32.pxd`).  `ilc_core.laws.norm_optimal` builds the tables,
validates and owns the float32 buffers."""
import numpy as np


cdef class F32Tables:
    """The model tables (float32, kept alive here) and their C view."""
    cdef F32Model m
    cdef object _keep

    def __init__(self, F0, dF0, c, dc, dh, float inv_step, float k2, float inv_A_p, float P_s,
                 float P_t, float A_s_cs, float k_s_cs, float g):
        cdef float[::1] t0 = np.ascontiguousarray(F0, dtype=np.float32)
        cdef float[::1] t1 = np.ascontiguousarray(dF0, dtype=np.float32)
        cdef float[::1] t2 = np.ascontiguousarray(c, dtype=np.float32)
        cdef float[::1] t3 = np.ascontiguousarray(dc, dtype=np.float32)
        cdef float[::1] t4 = np.ascontiguousarray(dh, dtype=np.float32)
        n = t0.shape[0]
        if n < 2 or not (t1.shape[0] == t2.shape[0] == t3.shape[0] == t4.shape[0] == n):
            raise ValueError("float32 model tables need one length >= 2")
        self._keep = (t0, t1, t2, t3, t4)
        self.m.F0 = &t0[0]; self.m.dF0 = &t1[0]; self.m.c = &t2[0]; self.m.dc = &t3[0]; self.m.dh = &t4[0]
        self.m.n = n
        self.m.inv_step = inv_step; self.m.k2 = k2; self.m.inv_A_p = inv_A_p
        self.m.P_s = P_s; self.m.P_t = P_t; self.m.A_s_cs = A_s_cs; self.m.k_s_cs = k_s_cs; self.m.g = g

    def lifted_model(self, const float[:, ::1] x_hat, float h, int substeps, float[:, :, ::1] A,
                     float[:, ::1] B, float[::1] C):
        with nogil:
            f32_linearise(&self.m, x_hat.shape[0], &x_hat[0, 0], h, substeps, &A[0, 0, 0], &B[0, 0], &C[0])

    def update(self, const float[::1] u, const float[::1] y, const float[:, ::1] x_hat,
               const float[::1] y_ref, const float[::1] b, const float[::1] a, const float[::1] zi,
               float h, int substeps, float w_u, float w_d, const float[::1] beta, float u_min,
               float u_max, float[::1] ext, float[::1] work, float[::1] du, float[::1] out,
               const float[::1] sqw=None):
        """Buffers sized by the caller: ext (n + 18,), work (12 n,), the rest (n,);
        sqw (n,) the square root of the error weight, or None (unweighted)."""
        cdef const float* w = NULL
        if sqw is not None:
            if sqw.shape[0] != u.shape[0]:
                raise ValueError("sqw must have the length of u")
            w = &sqw[0]
        with nogil:
            f32_norm_optimal_update_w(&self.m, u.shape[0], &u[0], &y[0], &x_hat[0, 0], &y_ref[0], &b[0],
                                      &a[0], &zi[0], h, substeps, w_u, w_d, w, &beta[0], u_min, u_max,
                                      &ext[0], &work[0], &du[0], &out[0])


def solve(const float[:, :, ::1] A, const float[:, ::1] B, const float[::1] C, const float[::1] e,
          float w_u, float w_d, float[:, ::1] gain, float[::1] du):
    with nogil:
        f32_riccati_solve(e.shape[0], &A[0, 0, 0], &B[0, 0], &C[0], &e[0], w_u, w_d, &gain[0, 0], &du[0])
