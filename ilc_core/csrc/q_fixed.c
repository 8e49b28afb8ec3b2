/* Uniform-grid table lookups of the fixed-point core (contract in q_fixed.h). */
#include "q_fixed.h"

int32_t q_lut1(const int32_t *table, ptrdiff_t n, int32_t x, int32_t x0, int s)
{
    /* t[i] + round((t[i+1] - t[i]) f / 2^s); the difference is taken in int64
     * (t[i+1] - t[i] can span 2^32). */
    int64_t u = (int64_t)x - x0;
    int64_t i, f;
    if (u <= 0) return table[0];
    i = u >> s;
    if (i >= (int64_t)n - 1) return table[n - 1];
    f = u - i * ((int64_t)1 << s);
    return (int32_t)(table[i] + q_rshift_round(((int64_t)table[i + 1] - table[i]) * f, s));
}

int32_t q_lut2(const int32_t *table, ptrdiff_t n1, ptrdiff_t n2,
               int32_t x1, int32_t x1_0, int s1,
               int32_t x2, int32_t x2_0, int s2)
{
    int64_t u1 = (int64_t)x1 - x1_0, u2 = (int64_t)x2 - x2_0;
    int64_t i1, i2, j2, f1, f2, g1, g2, acc;
    int64_t S1 = (int64_t)1 << s1, S2 = (int64_t)1 << s2;
    const int32_t *r0, *r1;
    if (u1 <= 0) {
        i1 = 0;
        f1 = 0;
    } else {
        i1 = u1 >> s1;
        f1 = u1 - i1 * S1;
        if (i1 >= (int64_t)n1 - 1) {
            i1 = n1 - 1;
            f1 = 0;
        }
    }
    if (u2 <= 0) {
        i2 = 0;
        f2 = 0;
    } else {
        i2 = u2 >> s2;
        f2 = u2 - i2 * S2;
        if (i2 >= (int64_t)n2 - 1) {
            i2 = n2 - 1;
            f2 = 0;
        }
    }
    /* at a clamped (or exact-node) axis the far neighbour has weight 0;
     * point it at the same row/column so nothing is read past the table */
    r0 = table + i1 * n2;
    r1 = f1 != 0 ? r0 + n2 : r0;
    g1 = S1 - f1;
    g2 = S2 - f2;
    j2 = f2 != 0 ? i2 + 1 : i2;
    acc = (int64_t)r0[i2] * g1 * g2 + (int64_t)r0[j2] * g1 * f2
        + (int64_t)r1[i2] * f1 * g2 + (int64_t)r1[j2] * f1 * f2;
    return (int32_t)q_rshift_round(acc, s1 + s2);
}
