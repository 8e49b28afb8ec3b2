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
