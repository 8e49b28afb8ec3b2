"""Exact-integer oracle of the fixed-point primitives (`_fixed.pxd`).

Every function is written from its mathematical definition with Python's
unbounded ints (floor division, no bit tricks), so the compiled kernels are
checked against the specification, not against a copy of themselves.

Rounding rule, everywhere: nearest, ties half up, round(q) = floor(q + 1/2).
Narrowing to int32 saturates.
"""
from __future__ import annotations

from math import isqrt

INT32_MAX = 2**31 - 1
INT32_MIN = -(2**31)
INT64_MAX = 2**63 - 1
INT64_MIN = -(2**63)


def sat(x: int, bits: int = 32) -> int:
    """Clamp x to the signed range of `bits` bits."""
    hi = 2 ** (bits - 1) - 1
    lo = -(2 ** (bits - 1))
    return hi if x > hi else lo if x < lo else x


def sat32(x: int) -> int:
    return sat(x, 32)


def round_div(n: int, d: int) -> int:
    """round(n / d) with ties half up, d != 0: floor(n/d + 1/2) = floor((2n + d) / 2d)."""
    if d < 0:
        n, d = -n, -d
    return (2 * n + d) // (2 * d)


def sat64_add(a: int, b: int) -> int:
    return sat(a + b, 64)


def add_sat(a: int, b: int) -> int:
    return sat32(a + b)


def sub_sat(a: int, b: int) -> int:
    return sat32(a - b)


def neg_sat(a: int) -> int:
    return sat32(-a)


def abs_sat(a: int) -> int:
    return sat32(abs(a))


def rshift_round(x: int, s: int) -> int:
    """round(x / 2^s)."""
    return round_div(x, 2**s)


def rshift_round32(x: int, s: int) -> int:
    return sat32(rshift_round(x, s))


def lshift_sat(a: int, s: int) -> int:
    return sat32(a * 2**s)


def mul_q(a: int, b: int, s: int) -> int:
    """sat32(round(a b / 2^s))."""
    return sat32(round_div(a * b, 2**s))


def div_round64(n: int, d: int) -> int:
    """round(n / d); d == 0 -> INT64_MAX / 0 / INT64_MIN by the sign of n."""
    if d == 0:
        return INT64_MAX if n > 0 else INT64_MIN if n < 0 else 0
    return round_div(n, d)


def div_q(a: int, b: int, s: int) -> int:
    """sat32(round(a 2^s / b)); b == 0 saturates by the sign of a (0/0 = 0)."""
    return sat32(div_round64(a * 2**s, b))


def isqrt64(n: int) -> int:
    return isqrt(n)


def isqrt64_round(n: int) -> int:
    """Nearest integer to sqrt(n): r or r + 1, whichever square is closer to
    n in the sense sqrt(n) >= r + 1/2  <=>  4n >= (2r + 1)^2."""
    r = isqrt(n)
    return r + 1 if 4 * n >= (2 * r + 1) ** 2 else r


def sqrt_q(a: int, f: int) -> int:
    """round(sqrt(a 2^f)) for a > 0, else 0; saturated to int32."""
    if a <= 0:
        return 0
    return sat32(isqrt64_round(a * 2**f))


def lut1(table, x: int, x0: int, s: int) -> int:
    """Linear interpolation of `table` (sequence of ints) at x; node k at x0 + k 2^s.

    Exact value t_i + (t_{i+1} - t_i) f / 2^s, rounded once (half up);
    clamped to the end nodes outside [x0, x0 + (n-1) 2^s].
    """
    n = len(table)
    u = x - x0
    if u <= 0:
        return int(table[0])
    i, f = divmod(u, 2**s)
    if i >= n - 1:
        return int(table[n - 1])
    t0, t1 = int(table[i]), int(table[i + 1])
    return t0 + round_div((t1 - t0) * f, 2**s)


def _axis(u: int, n: int, s: int) -> tuple[int, int]:
    if u <= 0:
        return 0, 0
    i, f = divmod(u, 2**s)
    if i >= n - 1:
        return n - 1, 0
    return i, f


def lut2(table, x1: int, x2: int, x1_0: int, s1: int, x2_0: int, s2: int) -> int:
    """Bilinear interpolation of a 2-D table (rows = x1) with one rounding;
    each axis clamped to its end nodes."""
    n1, n2 = len(table), len(table[0])
    i1, f1 = _axis(x1 - x1_0, n1, s1)
    i2, f2 = _axis(x2 - x2_0, n2, s2)
    S1, S2 = 2**s1, 2**s2

    def t(j, k):
        return int(table[min(j, n1 - 1)][min(k, n2 - 1)])

    acc = ((S1 - f1) * (S2 - f2) * t(i1, i2) + (S1 - f1) * f2 * t(i1, i2 + 1)
           + f1 * (S2 - f2) * t(i1 + 1, i2) + f1 * f2 * t(i1 + 1, i2 + 1))
    return round_div(acc, S1 * S2)


# ---------------------------------------------------------------------------
# Kernel oracles: the integer algorithms of `_fixed_kernels.pyx` written with
# the exact definitions above (docs/fixed_point.md §3).  `tab` is an
# `ilc_core.fixed.tables.ModelTables`; every argument and result is a Python int.

def shift_sat32(x: int, sh: int) -> int:
    """sat32(round(x / 2^sh)) (sh >= 0, capped at 63) or sat32(x 2^-sh) (sh >= -31)."""
    if sh >= 0:
        return sat32(round_div(x, 2 ** min(sh, 63)))
    return sat32(x * 2 ** min(-sh, 31))


def q_flow(tab, x1: int, x2: int) -> dict:
    """v Q30, P_p Q6 and the intermediates (sqrt_x2 Q32, T_sd Q18, phi Q30, s Q20)."""
    s_ = tab.shift
    ax = sat32(abs(x2))
    supply = x2 >= 0
    P_f = lut1(tab.P_f, x1, 0, s_)
    b = 0 if supply else 1
    T_sd = lut1(tab.T_sd[b], x1, 0, s_)
    T_g = lut1(tab.T_g[b], x1, 0, s_)
    D = max(0, (int(tab.P_s) - P_f) if supply else (P_f - int(tab.P_t)))
    sq = sqrt_q(ax, 25)
    p = mul_q(ax, sq, 28)
    w = sat32(round_div(T_sd * p, 2**31))
    r = min(round_div(T_g * p, 2**31), INT32_MAX)
    s = isqrt64_round(r * r + 4 * 2**40)
    phi = sat32(div_round64(2**51, r + s))
    psi = sat32(round_div(r * phi, 2**20))
    v = sat32(round_div(w * phi, 2**30))
    dP = round_div(D * psi, 2**30)
    return {"v": v if supply else -v, "P_p": sat32(P_f + dP if supply else P_f - dP),
            "sqrt_x2": sq, "T_sd": T_sd, "phi": phi, "s": s}


def q_dv_dx2(fl: dict) -> int:
    a = sat32(round_div(fl["T_sd"] * fl["sqrt_x2"], 2**28))
    a = sat32(round_div(a * fl["phi"], 2**30))
    a = sat32(round_div(a * fl["phi"], 2**30))
    return sat32(div_round64(3 * a * 2**22, fl["s"]))


def q_spool_drift(tab, x2: int, P_p: int) -> int:
    return sat32(-(round_div(int(tab.a22) * x2, 2**33) + round_div(int(tab.bP) * P_p, 2**28) + int(tab.c0)))


def q_lg_lf_h(tab, x1: int, x2: int) -> int:
    fl = q_flow(tab, x1, x2)
    t = sat32(round_div(lut1(tab.dh, x1, 0, tab.shift) * q_dv_dx2(fl), 2**24))
    return sat32(round_div(t * int(tab.g), 2**36))


def q_gain_times(mant, expo, idx_scale: int, idx_q: int, x1: int, e: int) -> tuple[int, int]:
    """K(x1) e in Q30 for both columns (mant, expo: (M, 2) sequences)."""
    M = len(mant)
    sidx = round_div(x1 * idx_scale, 2 ** (39 + idx_q - 24))
    if sidx <= 0:
        j, f = 0, 0
    else:
        j, f = divmod(sidx, 2**24)
        if j >= M - 1:
            j, f = M - 2, 2**24
    res = []
    for c in range(2):
        t0 = shift_sat32(int(mant[j][c]) * e, int(expo[j][c]) + 16 - 30)
        t1 = shift_sat32(int(mant[j + 1][c]) * e, int(expo[j + 1][c]) + 16 - 30)
        res.append(sat32(t0 + round_div((t1 - t0) * f, 2**24)))
    return res[0], res[1]


def q_observer_step(tab, mant, expo, idx_scale, idx_q, hstep, x1_max, x2_max, substeps,
                    x1: int, x2: int, u: int, y: int) -> tuple[int, int]:
    """One observer tick (docs/algorithms.md §1.1) in exact integers."""
    gu = sat32(round_div(int(tab.g) * u, 2**26))
    for _ in range(substeps):
        fl = q_flow(tab, x1, x2)
        e = sat32(y - lut1(tab.h, x1, 0, tab.shift))
        k1e, k2e = q_gain_times(mant, expo, idx_scale, idx_q, x1, e)
        r1 = sat32(fl["v"] + k1e)
        r2 = sat32(q_spool_drift(tab, x2, fl["P_p"]) + gu + k2e)
        x1, x2 = (min(max(x1 + round_div(hstep * r1, 2**31), 0), x1_max),
                  min(max(x2 + round_div(hstep * r2, 2**31), -x2_max), x2_max))
    return x1, x2


def q_filtfilt(x, coef) -> list[int]:
    """Zero-phase DF1 biquad with odd extension (padlen 9), Q30 coefficients,
    int64 accumulation with saturating adds."""
    n, pad = len(x), 9
    x = [int(v) for v in x]
    ext = ([sat32(2 * x[0] - x[pad - i]) for i in range(pad)] + x
           + [sat32(2 * x[n - 1] - x[n - 2 - i]) for i in range(pad)])
    b0, b1, b2, a1, a2 = (int(c) for c in coef)

    def run(seq):
        x1h = x2h = y1h = y2h = seq[0]
        out = []
        for xn in seq:
            acc = b0 * xn
            for term in (b1 * x1h, b2 * x2h, -a1 * y1h, -a2 * y2h):
                acc = sat64_add(acc, term)          # saturating, in this order
            yn = sat32(round_div(acc, 2**30))
            x2h, x1h, y2h, y1h = x1h, xn, y1h, yn
            out.append(yn)
        return out

    fwd = run(ext)
    bwd = run(fwd[::-1])[::-1]
    return bwd[pad:pad + n]


def q_plead(u, y, y_ref, L: int, L_sh: int, lead: int, coef, u_min: int, u_max: int) -> list[int]:
    """P-type with lead (docs/algorithms.md §3.3) in exact integers: u Q16,
    y and y_ref Q20, L a mantissa with the shift L_sh to Q16 mA."""
    n = len(u)
    e = q_filtfilt([sat32(int(a) - int(b)) for a, b in zip(y_ref, y)], coef)
    v = [sat32(int(u[k]) + shift_sat32(L * e[min(k + lead, n - 1)], L_sh)) for k in range(n)]
    return [min(max(w, u_min), u_max) for w in q_filtfilt(v, coef)]
