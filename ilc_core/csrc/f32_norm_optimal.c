/* Norm-optimal update in float32 (contract in f32_norm_optimal.h); the
 * float64 kernel ilc_core/laws/_norm_optimal.pyx is the same algorithm. */
#include "f32_norm_optimal.h"

/* sqrt by Newton from a bit-level first guess would differ between libms;
 * IEEE-754 requires sqrt correctly rounded, and both the M4F (VSQRT.F32)
 * and SSE (SQRTSS) do it in hardware, so the builtin is exact on both. */
#define F32_SQRT(x) __builtin_sqrtf(x)

typedef struct {
    float F0, dF0, c, dc;
} XFunc;

static ptrdiff_t grid_index(const F32Model *m, float x1, float *w)
{
    float s = x1 * m->inv_step;
    ptrdiff_t j;
    if (!(s > 0.0f)) {
        *w = 0.0f;
        return 0;
    }
    if (s >= (float)(m->n - 1)) {
        *w = 1.0f;
        return m->n - 2;
    }
    j = (ptrdiff_t)s;
    *w = s - (float)j;
    return j;
}

static float lerp(const float *t, ptrdiff_t j, float w)
{
    return t[j] + w * (t[j + 1] - t[j]);
}

typedef struct {
    float dv_dx1, dv_dx2, dP_dx1, dP_dx2;
} F32FlowD;

/* the partial derivatives of the massless-piston flow at (x1, x2): the
 * float64 piston_flow of clutch_model/_physics.pyx, in float32 */
static void flow_derivs(const F32Model *m, float x1, float x2, F32FlowD *out)
{
    float w, ax, alpha2, dalpha2, B, dB1, dB2, D, dD1, s, v, den, dv1 = 0.0f, dv2 = 0.0f;
    ptrdiff_t j = grid_index(m, x1, &w);
    XFunc f;
    f.F0 = lerp(m->F0, j, w);
    f.dF0 = lerp(m->dF0, j, w);
    f.c = lerp(m->c, j, w);
    f.dc = lerp(m->dc, j, w);
    ax = x2 < 0.0f ? -x2 : x2;
    alpha2 = m->k2 * ax * ax * ax;
    dalpha2 = 3.0f * m->k2 * x2 * ax;
    B = alpha2 * f.c * m->inv_A_p;
    dB1 = alpha2 * f.dc * m->inv_A_p;
    dB2 = dalpha2 * f.c * m->inv_A_p;
    if (x2 >= 0.0f) {
        D = m->P_s - f.F0 * m->inv_A_p;
        dD1 = -f.dF0 * m->inv_A_p;
    } else {
        D = f.F0 * m->inv_A_p - m->P_t;
        dD1 = f.dF0 * m->inv_A_p;
    }
    v = 0.0f;
    if (D > 0.0f && alpha2 > 0.0f) {
        s = F32_SQRT(B * B + 4.0f * alpha2 * D);
        v = 2.0f * alpha2 * D / (B + s);
        if (x2 >= 0.0f) {
            den = 2.0f * v + B;
            dv1 = (alpha2 * dD1 - v * dB1) / den;
            dv2 = (D * dalpha2 - v * dB2) / den;
        } else {
            v = -v;
            den = 2.0f * v - B;
            dv1 = (alpha2 * dD1 + v * dB1) / den;
            dv2 = (D * dalpha2 + v * dB2) / den;
        }
    }
    out->dv_dx1 = dv1;
    out->dv_dx2 = dv2;
    if (x2 < 0.0f && -f.c * v > 0.5f * f.F0) {
        out->dP_dx1 = 2.0f * v * dv1 / alpha2;
        out->dP_dx2 = 2.0f * v * dv2 / alpha2 - v * v * dalpha2 / (alpha2 * alpha2);
    } else {
        out->dP_dx1 = (f.dF0 + f.dc * v + f.c * dv1) * m->inv_A_p;
        out->dP_dx2 = f.c * dv2 * m->inv_A_p;
    }
}

void f32_linearise(const F32Model *m, ptrdiff_t n, const float *x_hat, float h, int substeps,
                   float *A, float *B, float *C)
{
    ptrdiff_t k;
    int j;
    F32FlowD fl;
    float bg = h * m->g, w;
    float s00, s01, s10, s11, a00, a01, a10, a11, t00, t01, t10, t11, b0, b1, c0;
    for (k = 0; k < n; k++) {
        flow_derivs(m, x_hat[2 * k], x_hat[2 * k + 1], &fl);
        /* one Euler sub-step of the linearised model: S = I + h J */
        s00 = 1.0f + h * fl.dv_dx1;
        s01 = h * fl.dv_dx2;
        s10 = -h * m->A_s_cs * fl.dP_dx1;
        s11 = 1.0f - h * (m->k_s_cs + m->A_s_cs * fl.dP_dx2);
        a00 = 1.0f;
        a01 = 0.0f;
        a10 = 0.0f;
        a11 = 1.0f;
        b0 = 0.0f;
        b1 = 0.0f;
        for (j = 0; j < substeps; j++) {
            c0 = s00 * b0 + s01 * b1;
            b1 = s10 * b0 + s11 * b1 + bg;
            b0 = c0;
            t00 = s00 * a00 + s01 * a10;
            t01 = s00 * a01 + s01 * a11;
            t10 = s10 * a00 + s11 * a10;
            t11 = s10 * a01 + s11 * a11;
            a00 = t00;
            a01 = t01;
            a10 = t10;
            a11 = t11;
        }
        A[4 * k] = a00;
        A[4 * k + 1] = a01;
        A[4 * k + 2] = a10;
        A[4 * k + 3] = a11;
        B[2 * k] = b0;
        B[2 * k + 1] = b1;
        j = (int)grid_index(m, x_hat[2 * k], &w);
        C[k] = lerp(m->dh, j, w);
    }
}

void f32_riccati_solve(ptrdiff_t n, const float *A, const float *B, const float *C, const float *e,
                       float w_u, float w_d, float *gain, float *du)
{
    float p00 = 0.0f, p01 = 0.0f, p02 = 0.0f, p11 = 0.0f, p12 = 0.0f, p22 = 0.0f;
    float r0 = 0.0f, r1 = 0.0f, r2 = 0.0f;
    float a00, a01, a10, a11, b0, b1, c, wdk, S, Hr, ph0, ph1, ph2, l0, l1, l2;
    float m00, m01, m11, n0, n1, x0, x1, p, d;
    ptrdiff_t k;
    for (k = n - 1; k >= 0; k--) {
        a00 = A[4 * k];
        a01 = A[4 * k + 1];
        a10 = A[4 * k + 2];
        a11 = A[4 * k + 3];
        b0 = B[2 * k];
        b1 = B[2 * k + 1];
        c = C[k];
        wdk = k >= 1 ? w_d : 0.0f;
        ph0 = p00 * b0 + p01 * b1 + p02;
        ph1 = p01 * b0 + p11 * b1 + p12;
        ph2 = p02 * b0 + p12 * b1 + p22;
        S = w_u + wdk + b0 * ph0 + b1 * ph1 + ph2;
        Hr = b0 * r0 + b1 * r1 + r2;
        l0 = a00 * ph0 + a10 * ph1;
        l1 = a01 * ph0 + a11 * ph1;
        l2 = -wdk;
        gain[4 * k] = l0 / S;
        gain[4 * k + 1] = l1 / S;
        gain[4 * k + 2] = l2 / S;
        gain[4 * k + 3] = Hr / S;
        m00 = p00 * a00 + p01 * a10;
        m01 = p00 * a01 + p01 * a11;
        n0 = p01 * a00 + p11 * a10;
        n1 = p01 * a01 + p11 * a11;
        x0 = a00 * m00 + a10 * n0;
        x1 = a00 * m01 + a10 * n1;
        m11 = a01 * m01 + a11 * n1;
        n0 = a00 * r0 + a10 * r1 + c * e[k] - l0 * Hr / S;
        n1 = a01 * r0 + a11 * r1 - l1 * Hr / S;
        r2 = -l2 * Hr / S;
        r0 = n0;
        r1 = n1;
        p00 = c * c + x0 - l0 * l0 / S;
        p01 = x1 - l0 * l1 / S;
        p11 = m11 - l1 * l1 / S;
        p02 = -l0 * l2 / S;
        p12 = -l1 * l2 / S;
        p22 = wdk - l2 * l2 / S;
    }
    x0 = 0.0f;
    x1 = 0.0f;
    p = 0.0f;
    for (k = 0; k < n; k++) {
        d = gain[4 * k + 3] - (gain[4 * k] * x0 + gain[4 * k + 1] * x1 + gain[4 * k + 2] * p);
        du[k] = d;
        a00 = A[4 * k];
        a01 = A[4 * k + 1];
        a10 = A[4 * k + 2];
        a11 = A[4 * k + 3];
        n0 = a00 * x0 + a01 * x1 + B[2 * k] * d;
        x1 = a10 * x0 + a11 * x1 + B[2 * k + 1] * d;
        x0 = n0;
        p = d;
    }
}

void f32_filtfilt(const float *b, const float *a, const float *zi, const float *x, ptrdiff_t n,
                  float *ext, float *out)
{
    ptrdiff_t i, total = n + 2 * F32_PAD;
    float z0, z1, xi, yi;
    for (i = 0; i < F32_PAD; i++) {
        ext[i] = 2.0f * x[0] - x[F32_PAD - i];
        ext[F32_PAD + n + i] = 2.0f * x[n - 1] - x[n - 2 - i];
    }
    for (i = 0; i < n; i++) ext[F32_PAD + i] = x[i];
    /* forward pass, direct form II transposed, state zi * first sample */
    z0 = zi[0] * ext[0];
    z1 = zi[1] * ext[0];
    for (i = 0; i < total; i++) {
        xi = ext[i];
        yi = b[0] * xi + z0;
        z0 = b[1] * xi + z1 - a[1] * yi;
        z1 = b[2] * xi - a[2] * yi;
        ext[i] = yi;
    }
    /* backward pass over the reversed output */
    z0 = zi[0] * ext[total - 1];
    z1 = zi[1] * ext[total - 1];
    for (i = total - 1; i >= 0; i--) {
        xi = ext[i];
        yi = b[0] * xi + z0;
        z0 = b[1] * xi + z1 - a[1] * yi;
        z1 = b[2] * xi - a[2] * yi;
        ext[i] = yi;
    }
    for (i = 0; i < n; i++) out[i] = ext[F32_PAD + i];
}

void f32_norm_optimal_update(const F32Model *m, ptrdiff_t n, const float *u, const float *y,
                             const float *x_hat, const float *y_ref, const float *b, const float *a,
                             const float *zi, float h, int substeps, float w_u, float w_d,
                             const float *beta, float u_min, float u_max, float *ext, float *work,
                             float *du, float *out)
{
    f32_norm_optimal_update_w(m, n, u, y, x_hat, y_ref, b, a, zi, h, substeps, w_u, w_d, NULL, beta,
                              u_min, u_max, ext, work, du, out);
}

void f32_norm_optimal_update_w(const F32Model *m, ptrdiff_t n, const float *u, const float *y,
                               const float *x_hat, const float *y_ref, const float *b, const float *a,
                               const float *zi, float h, int substeps, float w_u, float w_d,
                               const float *sqw, const float *beta, float u_min, float u_max,
                               float *ext, float *work, float *du, float *out)
{
    float *A = work, *B = work + 4 * n, *C = work + 6 * n, *e = work + 7 * n, *gain = work + 8 * n;
    float v;
    ptrdiff_t k;
    for (k = 0; k < n; k++) out[k] = y_ref[k] - y[k];
    f32_filtfilt(b, a, zi, out, n, ext, e);
    f32_linearise(m, n, x_hat, h, substeps, A, B, C);
    if (sqw != NULL) {
        /* the error weight q_k: rows of G and e scaled by sqrt(q_k) */
        for (k = 0; k < n; k++) {
            e[k] = sqw[k] * e[k];
            C[k] = sqw[k] * C[k];
        }
    }
    f32_riccati_solve(n, A, B, C, e, w_u, w_d, gain, du);
    for (k = 0; k < n; k++) {
        v = u[k] + beta[k] * du[k];
        out[k] = v < u_min ? u_min : (v > u_max ? u_max : v);
    }
}
