/* Norm-optimal learning update in float32 (docs/algorithms.md 3.5), portable
 * C99 for a Cortex-M4F's single-precision FPU.
 *
 * The nominal model is linearised along the observer estimate x_hat at the
 * observer's own step (substeps Euler steps of h per tick), then one backward
 * Riccati sweep (3 x 3) and one forward sweep give du, O(N); the update is
 * u_{i+1} = clip(u_i + beta du).  The same algorithm as the float64 kernel
 * (ilc_core/laws/_norm_optimal.pyx), in float32 throughout, with the x1-only
 * model functions (preload force, damping, torque slope and their slopes)
 * read from tables instead of evaluated with erf/exp: no libm at all, only
 * + - * / and comparisons, so host and target give the same bits when both
 * compile with -ffp-contract=off (no fused multiply-add) and IEEE float32
 * evaluation (FLT_EVAL_METHOD 0: SSE on x86-64, the FPv4 on the M4F).
 *
 * Contract: no heap, no hidden state; every buffer is the caller's. */
#ifndef ILC_F32_NORM_OPTIMAL_H
#define ILC_F32_NORM_OPTIMAL_H

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Nominal model for the linearisation.  Tables on a uniform grid over x1:
 * node j at x1 = j / inv_step [m], n nodes, inputs outside clamped. */
typedef struct F32Model {
    const float *F0;     /* F_s + k_rs x1 + F_c(x1) [N] */
    const float *dF0;    /* dF0/dx1 [N/m] */
    const float *c;      /* c_p + sq_factor squeeze_damping(x1) [N s/m] */
    const float *dc;     /* dc/dx1 [N s/m^2] */
    const float *dh;     /* h'(x1) [N m/m] */
    ptrdiff_t n;         /* >= 2 */
    float inv_step;      /* 1 / grid step [1/m] */
    float k2;            /* (C_Q / A_p)^2 [m^3/(s^2 Pa) per m^3] */
    float inv_A_p;       /* 1 / A_p [1/m^2] */
    float P_s, P_t;      /* supply, tank pressure [Pa] */
    float A_s_cs;        /* A_s / c_s [m/(s Pa)] */
    float k_s_cs;        /* k_s / c_s [1/s] */
    float g;             /* K_mag / c_s [m/(s mA)] */
} F32Model;

/** Floats of `work` per tick (A 4, B 2, C 1, e 1, gain 4). */
enum { F32_NO_WORK_PER_TICK = 12, F32_PAD = 9 };

/** A (n, 2, 2), B (n, 2), C (n,) of the model linearised along x_hat (n, 2) [m]. */
void f32_linearise(const F32Model *m, ptrdiff_t n, const float *x_hat, float h, int substeps,
                   float *A, float *B, float *C);

/** du (n,) minimising sum (e_k - C_k dx1_k)^2 + w_u du_k^2 + w_d sum (du_k - du_{k-1})^2;
 *  gain (n, 4) scratch. */
void f32_riccati_solve(ptrdiff_t n, const float *A, const float *B, const float *C, const float *e,
                       float w_u, float w_d, float *gain, float *du);

/** scipy.signal.filtfilt(b, a, x) of a biquad (b, a (3,), a[0] = 1, zi (2,) its
 *  lfilter_zi), odd padding of 9; ext (n + 18); n > 9; out may alias x. */
void f32_filtfilt(const float *b, const float *a, const float *zi, const float *x, ptrdiff_t n,
                  float *ext, float *out);

/** The whole update: e = Q(y_ref - y), du from the sweeps, out = clip(u + beta du).
 *  u, y, y_ref, beta, du, out (n,); x_hat (n, 2); ext (n + 18); work (12 n);
 *  h = Ts / substeps [s]. */
void f32_norm_optimal_update(const F32Model *m, ptrdiff_t n, const float *u, const float *y,
                             const float *x_hat, const float *y_ref, const float *b, const float *a,
                             const float *zi, float h, int substeps, float w_u, float w_d,
                             const float *beta, float u_min, float u_max, float *ext, float *work,
                             float *du, float *out);

/** The same with a per-tick error weight q_k >= 0 (robust-norm-optimal): the cost
 *  ||e - G du||^2_Q + w_u ||du||^2 + w_d ||D du||^2 with Q = diag(q), passed as
 *  sqw = sqrt(q) (n,); sqw == NULL is the unweighted update, bit for bit. */
void f32_norm_optimal_update_w(const F32Model *m, ptrdiff_t n, const float *u, const float *y,
                               const float *x_hat, const float *y_ref, const float *b, const float *a,
                               const float *zi, float h, int substeps, float w_u, float w_d,
                               const float *sqw, const float *beta, float u_min, float u_max,
                               float *ext, float *work, float *du, float *out);

#ifdef __cplusplus
}
#endif

#endif /* ILC_F32_NORM_OPTIMAL_H */
