/* Fixed-point kernels of the observer and the learning updates (kernel "q"),
 * portable C99, no floating point.
 *
 * Every value is an int32 in the Q-format named next to it (physical value =
 * stored / 2^q; the table of formats is ilc_core.fixed.tables.FORMATS and
 * docs/fixed_point.md).  Arithmetic as in q_fixed.h: int64 products and sums,
 * round half up, saturation on every narrowing.  The algorithms are those of
 * docs/algorithms.md (section 1 observer, 2 signal processing, 3 laws).
 *
 * Contract: no heap, no hidden state, no error path; every buffer is owned
 * and sized by the caller (on the host, ilc_core.fixed.fixedpoint checks the
 * sizes; on the target, the firmware's static buffers).  Pointers to const
 * data are only read.  Lengths are ptrdiff_t.
 */
#ifndef ILC_Q_KERNELS_H
#define ILC_Q_KERNELS_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

enum {
    Q_PAD = 9,        /* filtfilt's padlen for one biquad (docs/algorithms.md 2.1) */
    Q_IDX_FRAC = 24   /* fraction bits of the gain-table index */
};

/* Nominal model tables on the uniform x1 grid: node k at x1 = k 2^s (Q39). */
typedef struct QModel {
    const int32_t *h;       /* Q16 N m */
    const int32_t *dh;      /* Q4 N m/m */
    const int32_t *P_f;     /* Q6 Pa, F0 / A_p */
    const int32_t *T_sd_s;  /* Q18, k sqrt(P_s - P_f), supply branch (x2 >= 0) */
    const int32_t *T_sd_e;  /* Q18, k sqrt(P_f - P_t), exhaust branch */
    const int32_t *T_g_s;   /* Q8, k c / (A_p sqrt D), supply */
    const int32_t *T_g_e;   /* Q8, exhaust */
    ptrdiff_t n;            /* nodes per table, >= 2 */
    int s;                  /* grid step 2^s LSB of x1 */
    int32_t P_s, P_t;       /* Q6 Pa */
    int32_t a22;            /* Q24 1/s, k_s / c_s */
    int32_t bP;             /* Q52 m/(s Pa), A_s / c_s */
    int32_t c0;             /* Q30 m/s, (k_s x_s0 + K_mag I_0) / c_s */
    int32_t g;              /* Q40 m/(s mA), K_mag / c_s */
} QModel;

/* Flow solution at one (x1, x2) and the intermediates dv/dx2 reuses. */
typedef struct QFlow {
    int32_t v;              /* Q30 m/s */
    int32_t P_p;            /* Q6 Pa */
    int32_t sqrt_x2;        /* Q32 m^0.5, sqrt|x2| */
    int32_t T_sd;           /* Q18, of the active branch */
    int32_t phi;            /* Q30, 2 / (r + sqrt(r^2 + 4)) */
    int64_t s;              /* Q20, sqrt(r^2 + 4) */
} QFlow;

/* Observer gain K(x1) on the float design's own grid (M nodes on
 * [0, x1_max]), one mantissa and one exponent per entry (K = mant / 2^expo
 * [m/s per N m]): the gain spans 27 decades, more than any Q-format holds. */
typedef struct QGain {
    const int32_t *mant;    /* (M, 2) row-major */
    const int32_t *expo;    /* (M, 2) fraction bits */
    ptrdiff_t M;            /* >= 2 */
    int32_t idx_scale;      /* (M - 1) / x1_max [1/m] in Q(idx_q) */
    int idx_q;
} QGain;

typedef struct QObsState {
    int32_t x1, x2;         /* Q39 m */
    int32_t hstep;          /* Q40 s, Ts / substeps */
    int32_t x1_max, x2_max; /* Q39 m, clamp box */
    int substeps;           /* >= 1 */
} QObsState;

/* 1/Ts constants of the derivative stencils, each with its fraction bits. */
typedef struct QDeriv {
    int32_t inv_2ts;        /* 1 / (2 Ts) [1/s] */
    int32_t inv_ts;         /* 1 / Ts [1/s] */
    int32_t inv_ts2;        /* 1 / Ts^2 [1/s^2] */
    int q_2ts, q_ts, q_ts2;
} QDeriv;

/** sat32(round(x / 2^sh)) for sh >= 0, sat32(x 2^-sh) for sh < 0; shifts
 *  beyond 63 act as 63, beyond -31 as -31. */
int32_t q_shift_sat32(int64_t x, int sh);

/** Piston velocity v (Q30 m/s) and chamber pressure P_p (Q6 Pa) at x1, x2
 *  (Q39 m), plus the intermediates of dv/dx2. */
void q_flow(const QModel *m, int32_t x1, int32_t x2, QFlow *out);
/** dv/dx2 in Q24 1/s (>= 0) from a q_flow result. */
int32_t q_dv_dx2(const QFlow *fl);
/** h(x1) in Q16 N m. */
int32_t q_torque(const QModel *m, int32_t x1);
/** dx2/dt at u = 0 in Q30 m/s; x2 Q39, P_p Q6. */
int32_t q_spool_drift(const QModel *m, int32_t x2, int32_t P_p);
/** L_g L_f h = h'(x1) dv/dx2 g in Q8 N m/(mA s^2). */
int32_t q_lg_lf_h(const QModel *m, int32_t x1, int32_t x2);
/** K(x1) e in Q30 m/s for both columns; e in Q16 N m. */
void q_gain_times(const QGain *K, int32_t x1, int32_t e, int32_t *k1e, int32_t *k2e);

/** One observer tick (docs/algorithms.md 1.1): u Q16 mA, y Q16 N m. */
void q_observer_step(const QModel *m, const QGain *K, QObsState *st, int32_t u, int32_t y);
/** n ticks; out (n, 2) row-major gets x_hat[k] (Q39) before tick k's update. */
void q_observer_run(const QModel *m, const QGain *K, QObsState *st,
                    const int32_t *u, const int32_t *y, ptrdiff_t n, int32_t *out);

/** Zero-phase Q-filter (docs/algorithms.md 2.1), coef (5,) Q30 b0 b1 b2 a1 a2;
 *  n > Q_PAD, work (n + 2 Q_PAD).  x and out may be the same buffer. */
void q_filtfilt(const int32_t *x, ptrdiff_t n, const int32_t *coef, int32_t *work, int32_t *out);
/** docs/algorithms.md 2.2 on s (n >= 3) in Q(q_in): d1 in Q(q_d1), d2 in Q(q_d2). */
void q_derivs(const int32_t *s, ptrdiff_t n, const QDeriv *c, int q_in, int q_d1, int q_d2,
              int32_t *d1, int32_t *d2);

/** Proposed law, paper eq. 6 on filtered errors (docs/algorithms.md 2.3, 3.1).
 *  u Q16 mA; y Q20 N m; x_hat (n, 2) Q39 m; y_ref (3, n) rows Q20 / Q8 / Q4
 *  (only y_d is read); z_ref (3, n) rows Q39 / Q30 / Q20 (z_d, z_d' read);
 *  G (6, n) mantissas, G_sh[j] the shift that brings G_j e_j to Q16 mA.
 *  sig (6, n) scratch: ey Q20, ey' Q8, ey'' Q4, ep Q30, ep' Q20, ep'' Q10;
 *  work (n + 2 Q_PAD).  out (n,) Q16 mA clipped to [u_min, u_max]; n > 3 Q_PAD. */
void q_proposed(const QModel *m, ptrdiff_t n, const int32_t *u, const int32_t *y,
                const int32_t *x_hat, const int32_t *y_ref, const int32_t *z_ref,
                const int32_t *G, const int *G_sh, const int32_t *coef, const QDeriv *dc,
                int32_t u_min, int32_t u_max, int32_t *work, int32_t *sig, int32_t *out);

/** Ahn et al. on the filtered torque error (docs/algorithms.md 2.3, 3.2).
 *  s2(t) = min(s2_cap, 1/LgLfh) in Q(q_s2) [mA/(N m/s^2)] (s2_cap where
 *  LgLfh <= 0); s0, s1 mantissas with their shifts to Q16 mA.  sig (6, n)
 *  scratch: ey, ey', ey'' as in q_proposed; row 3 receives s2(t). */
void q_conventional(const QModel *m, ptrdiff_t n, const int32_t *u, const int32_t *y,
                    const int32_t *x_hat, const int32_t *y_ref, int32_t s0, int s0_sh,
                    int32_t s1, int s1_sh, int32_t s2_cap, int q_s2, const int32_t *coef,
                    const QDeriv *dc, int32_t u_min, int32_t u_max, int32_t *work,
                    int32_t *sig, int32_t *out);

/** Practitioners' baseline, P-type with phase lead (docs/algorithms.md 3.3):
 *  e = Q(y_d - y) (Q20 N m), u_{i+1} = clip(Q(u + L e(t + lead)), u_min, u_max)
 *  with the tail padded by the last value.  u, out Q16 mA; y, y_ref (n,) Q20
 *  N m; L a mantissa, L_sh the shift that brings L e to Q16 mA; 0 <= lead;
 *  sig (n,) scratch (receives e), work (n + 2 Q_PAD); n > Q_PAD.  out may
 *  not alias u. */
void q_plead(ptrdiff_t n, const int32_t *u, const int32_t *y, const int32_t *y_ref, int32_t L,
             int L_sh, ptrdiff_t lead, const int32_t *coef, int32_t u_min, int32_t u_max,
             int32_t *work, int32_t *sig, int32_t *out);

#ifdef __cplusplus
}
#endif

#endif /* ILC_Q_KERNELS_H */
