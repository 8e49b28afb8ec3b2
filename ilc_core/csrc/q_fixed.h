/* Fixed-point primitives of the TCU's core (kernel "q"), portable C99.
 *
 * Semantics (CMSIS-DSP style, docs/fixed_point.md section 1):
 *   - values are int32 in a Q-format chosen per signal; products and sums are
 *     accumulated in int64;
 *   - every narrowing rounds to nearest, ties half up (towards +inf):
 *     round(x / 2^s) = floor(x / 2^s + 1/2).  One rule everywhere: shifts,
 *     Q multiplies, divisions, table interpolation, square roots;
 *   - every narrowing to int32 saturates to [INT32_MIN, INT32_MAX], never wraps;
 *   - `>>` on a negative int64 is an arithmetic shift (implementation-defined
 *     in C99; gcc, clang, armcc and IAR all shift arithmetically, C23 requires it).
 *
 * The scalar helpers are `static inline` here for the reason CMSIS keeps
 * __SSAT in a header: every kernel that includes this file inlines them.
 * Contract: pure, no allocation, no floating point, defined for every input
 * in the stated domain.  Shift counts are the caller's contract (the Python
 * wrappers in ilc_core/fixed/_fixed.pyx check them; the kernels do not).
 */
#ifndef ILC_Q_FIXED_H
#define ILC_Q_FIXED_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/** Saturate an int64 to int32. */
static inline int32_t q_sat32(int64_t x)
{
    if (x > INT32_MAX) return INT32_MAX;
    if (x < INT32_MIN) return INT32_MIN;
    return (int32_t)x;
}

/** a + b on int64, saturating at INT64_MIN / INT64_MAX. */
static inline int64_t q_sat64_add(int64_t a, int64_t b)
{
    if (b > 0 && a > INT64_MAX - b) return INT64_MAX;
    if (b < 0 && a < INT64_MIN - b) return INT64_MIN;
    return a + b;
}

static inline int32_t q_add_sat(int32_t a, int32_t b) { return q_sat32((int64_t)a + b); }
static inline int32_t q_sub_sat(int32_t a, int32_t b) { return q_sat32((int64_t)a - b); }

/** -a; -INT32_MIN saturates to INT32_MAX. */
static inline int32_t q_neg_sat(int32_t a) { return q_sat32(-(int64_t)a); }

static inline int32_t q_abs_sat(int32_t a) { return a < 0 ? q_sat32(-(int64_t)a) : a; }

/** round(x / 2^s), ties half up; 0 <= s <= 63.  Cannot overflow:
 *  floor(x / 2^s) + (bit s-1 of x) is (x + 2^(s-1)) >> s without the sum. */
static inline int64_t q_rshift_round(int64_t x, int s)
{
    if (s <= 0) return x;
    return (x >> s) + ((x >> (s - 1)) & 1);
}

/** sat32(round(x / 2^s)); 0 <= s <= 63. */
static inline int32_t q_rshift_round32(int64_t x, int s) { return q_sat32(q_rshift_round(x, s)); }

/** sat32(a * 2^s); 0 <= s <= 31 (a * 2^31 fits int64). */
static inline int32_t q_lshift_sat(int32_t a, int s) { return q_sat32((int64_t)a * ((int64_t)1 << s)); }

/** sat32(round(a * b / 2^s)); 0 <= s <= 62.  Qm * Qn >> s is Q(m+n-s); the
 *  product is exact in int64 (|a b| <= 2^62, also for INT32_MIN^2). */
static inline int32_t q_mul_q(int32_t a, int32_t b, int s)
{
    return q_sat32(q_rshift_round((int64_t)a * b, s));
}

/** round(n / d), ties half up; |n| <= 2^62, |d| < 2^32.  d == 0 returns
 *  INT64_MAX, 0 or INT64_MIN by the sign of n (a caller's q_sat32 turns that
 *  into INT32_MAX / 0 / INT32_MIN). */
static inline int64_t q_div_round64(int64_t n, int64_t d)
{
    int64_t q, r;
    if (d == 0) return n > 0 ? INT64_MAX : (n < 0 ? INT64_MIN : 0);
    if (d < 0) {
        n = -n;
        d = -d;
    }
    q = n / d;              /* C99: truncation towards zero */
    r = n - q * d;
    if (r < 0) {            /* floor division */
        q -= 1;
        r += d;
    }
    if (2 * r >= d) q += 1; /* fractional part >= 1/2: half up */
    return q;
}

/** sat32(round(a * 2^s / b)); 0 <= s <= 31.  Qm / Qn << s is Q(m-n+s).
 *  b == 0 saturates by the sign of a (0 / 0 = 0). */
static inline int32_t q_div_q(int32_t a, int32_t b, int s)
{
    return q_sat32(q_div_round64((int64_t)a * ((int64_t)1 << s), b));
}

/** floor(sqrt(n)) by the digit-by-digit (shift-subtract) method: no
 *  multiply, no FPU, 32 iterations. */
static inline uint64_t q_isqrt64(uint64_t n)
{
    uint64_t res = 0;
    uint64_t bit = (uint64_t)1 << 62;
    while (bit > n) bit >>= 2;
    while (bit != 0) {
        if (n >= res + bit) {
            n -= res + bit;
            res = (res >> 1) + bit;
        } else {
            res >>= 1;
        }
        bit >>= 2;
    }
    return res;
}

/** Nearest integer to sqrt(n) (no ties exist for integer n). */
static inline uint64_t q_isqrt64_round(uint64_t n)
{
    uint64_t r = q_isqrt64(n);
    if (n - r * r > r) r += 1;  /* n >= r^2 + r + 1  <=>  sqrt(n) > r + 1/2 */
    return r;
}

/** round(sqrt(a / 2^f)) in Q(f), i.e. round(sqrt(a 2^f)); 0 <= f <= 31.
 *  a <= 0 returns 0 (defined, no NaN); the one result above INT32_MAX
 *  (a = INT32_MAX, f = 31) saturates. */
static inline int32_t q_sqrt_q(int32_t a, int f)
{
    if (a <= 0) return 0;
    return q_sat32((int64_t)q_isqrt64_round((uint64_t)a << f));
}

/* Uniform-grid tables.  Node k sits at x = x0 + k 2^s in the input's
 * Q-format: index = (x - x0) >> s, fraction = the low s bits, so there is no
 * division on the target.  Inputs left of node 0 or right of the last node
 * take the end value (no extrapolation). */

/** Linear interpolation; n >= 1, 0 <= s <= 30.  The result lies between two
 *  nodes, so it cannot overflow. */
int32_t q_lut1(const int32_t *table, ptrdiff_t n, int32_t x, int32_t x0, int s);

/** Bilinear interpolation on a row-major (n1, n2) grid (x1 = row), one
 *  rounding: round(sum t_jk w_jk / 2^(s1+s2)); requires s1 + s2 <= 31.  Each
 *  axis is clamped to its end nodes separately. */
int32_t q_lut2(const int32_t *table, ptrdiff_t n1, ptrdiff_t n2,
               int32_t x1, int32_t x1_0, int s1,
               int32_t x2, int32_t x2_0, int s2);

#ifdef __cplusplus
}
#endif

#endif /* ILC_Q_FIXED_H */
