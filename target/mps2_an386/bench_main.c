/* The target bench image: what the TCU runs, on the golden trial (N = 400),
 * between marker calls that the host counts instructions between
 * (clutch_ilc/bench_target.py: QEMU -singlestep -d exec,nochain).
 *
 * One image per law the firmware ships (BENCH_LAW: 1 proposed, 2
 * conventional, 3 plead, 4 norm-optimal in float32, 5 robust-norm-optimal in
 * float32: the same update with its error weight), so flash and RAM are
 * those of a firmware with the observer and that law.  Segments, in this
 * order: N control ticks (one observer step plus the command, i.e. the
 * learned input of that tick), then one learning update.  Every trial buffer is
 * a static array sized for N, so `arm-none-eabi-size` counts them in RAM; the
 * model tables, gains and reference are flash constants; the recorded trial
 * (u, y, x_hat) is copied from its .stimulus section into the RAM buffers a
 * TCU would have filled during the trial.  Prints the stack high-water mark. */
#include <stddef.h>
#include <stdint.h>

#define GV_STIMULUS __attribute__((section(".stimulus")))
#include "golden_vectors.h"   /* and, after the vectors, f32_norm_optimal.h and q_kernels.h */
#include "semihost.h"

#define N GV_ILC_N

size_t stack_high_water(void);

/* the trial buffers of a TCU */
static int32_t u[N], y[N], x_hat[2 * N], y_ref[3 * N], z_ref[3 * N];
#if BENCH_LAW >= 4
static float fu[N], fy[N], fx_hat[2 * N], fy_ref[N], fbeta[N];
static float f_ext[N + 2 * F32_PAD], f_work[F32_NO_WORK_PER_TICK * N], f_du[N], f_next[N];
#else
static int32_t work[N + 2 * Q_PAD], sig[6 * N], u_next[N];
#endif
static volatile int32_t command_sink;

/* markers: the host counts the instructions executed from the first
 * instruction of bench_begin to the first of bench_end */
__attribute__((noinline)) void bench_begin(void) { __asm__ volatile("" ::: "memory"); }
__attribute__((noinline)) void bench_end(void) { __asm__ volatile("" ::: "memory"); }

static void put_u(unsigned long v)
{
    char buf[16];
    int i = 15;
    buf[i] = '\0';
    do {
        buf[--i] = (char)('0' + (int)(v % 10u));
        v /= 10u;
    } while (v != 0);
    semihost_write0(buf + i);
}

/** One 1 ms tick of the TCU: observer step on the measured torque and the
 *  current commanded in this tick (the learned input u_i(k)). */
static int32_t control_tick(const QModel *m, const QGain *K, QObsState *st, ptrdiff_t k, int32_t y_meas)
{
    int32_t cmd = u[k];
    q_observer_step(m, K, st, cmd, y_meas);
    return cmd;
}

int main(void)
{
    static const QDeriv dc = GV_DERIV;
    QModel m;
    QGain K;
    QObsState st;
    ptrdiff_t k;
    const int32_t u_max = (int32_t)1200 * 65536;
    (void)dc;
    (void)u_max;
    for (k = 0; k < N; k++) {
        u[k] = GV_ILC_IN[k];
        y[k] = GV_ILC_IN[N + k];
        x_hat[2 * k] = GV_ILC_XHAT[2 * k];
        x_hat[2 * k + 1] = GV_ILC_XHAT[2 * k + 1];
    }
    for (k = 0; k < 3 * N; k++) {
        y_ref[k] = GV_ILC_IN[4 * N + k];
        z_ref[k] = GV_ILC_IN[7 * N + k];
    }
    gv_qmodel(&m);
    gv_qgain(&K);
    gv_qobs_state(&st);

    /* the observer's torque input is Q16 (the learning update's is Q20) */
    for (k = 0; k < N; k++) {
        int32_t y16 = (int32_t)((y[k] >> 4) + ((y[k] >> 3) & 1));
        bench_begin();
        command_sink = control_tick(&m, &K, &st, k, y16);
        bench_end();
    }
#if BENCH_LAW == 1
    bench_begin();
    q_proposed(&m, N, u, y, x_hat, y_ref, z_ref, GV_ILC_G, GV_G_SH, GV_COEF, &dc, 0, u_max, work, sig,
               u_next);
    bench_end();
#elif BENCH_LAW == 2
    bench_begin();
    q_conventional(&m, N, u, y, x_hat, y_ref, GV_S01, GV_S2_CAP, GV_Q_S2, GV_COEF, &dc, 0, u_max, work,
                   sig, u_next);
    bench_end();
#elif BENCH_LAW == 3
    bench_begin();
    q_plead(N, u, y, y_ref, GV_PLEAD_L, GV_PLEAD_L_SH, GV_PLEAD_LEAD, GV_COEF, 0, u_max, work, sig,
            u_next);
    bench_end();
#elif BENCH_LAW == 4 || BENCH_LAW == 5
    {
        F32Model fm;
#if BENCH_LAW == 5
        const float *sqw = GV_F32_SQW;   /* robust-norm-optimal: the error weight as sqrt(q) */
#else
        const float *sqw = NULL;
#endif
        gv_f32_model(&fm);
        for (k = 0; k < N; k++) {
            fu[k] = GV_F32_U[k];
            fy[k] = GV_F32_Y[k];
            fx_hat[2 * k] = GV_F32_XHAT[2 * k];
            fx_hat[2 * k + 1] = GV_F32_XHAT[2 * k + 1];
            fy_ref[k] = GV_F32_YREF[k];
            fbeta[k] = GV_F32_BETA[k];
        }
        bench_begin();
        f32_norm_optimal_update_w(&fm, N, fu, fy, fx_hat, fy_ref, GV_F32_B, GV_F32_A, GV_F32_ZI, GV_F32_H,
                                  GV_F32_SUBSTEPS, GV_F32_W_U, GV_F32_W_D, sqw, fbeta, 0.0f, 1200.0f, f_ext,
                                  f_work, f_du, f_next);
        bench_end();
    }
#else
#error "BENCH_LAW must be 1..5"
#endif
    semihost_write0("stack_bytes ");
    put_u((unsigned long)stack_high_water());
    semihost_write0("\n");
    return 0;
}
