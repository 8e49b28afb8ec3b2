# Fixed-point primitives for the FPU-less TCU build (kernel="q").
#
# Semantics (CMSIS-DSP style, written down once here and in docs/fixed_point.md):
#   * values are int32 in a Q-format chosen per signal (docs/fixed_point.md);
#     products and sums are accumulated in int64;
#   * every narrowing rounds to nearest, ties **half up** (towards +inf):
#     round(x / 2^s) = floor(x / 2^s + 1/2).  One rule everywhere: shifts,
#     Q multiplies, divisions, table interpolation;
#   * every narrowing to int32 saturates to [INT32_MIN, INT32_MAX], never wraps;
#   * `>>` on a negative int64 is an arithmetic shift (gcc, clang, armcc, IAR).
#
# The scalar helpers are `cdef inline` here, in the .pxd, for the same reason
# CMSIS keeps `__SSAT`/`clip_q63_to_q31` in a header: every kernel module that
# cimports them gets them inlined.  Contract: pure, `noexcept nogil`, no
# allocation, defined for every input in the stated domain (shift counts are
# the caller's contract, checked by the Python wrappers in _fixed.pyx).
from libc.stdint cimport int32_t, int64_t, uint64_t, INT32_MAX, INT32_MIN, INT64_MAX, INT64_MIN

cdef inline int32_t sat32(int64_t x) noexcept nogil:
    """Saturate an int64 to int32."""
    if x > INT32_MAX:
        return INT32_MAX
    if x < INT32_MIN:
        return INT32_MIN
    return <int32_t>x

cdef inline int64_t sat64_add(int64_t a, int64_t b) noexcept nogil:
    """a + b on int64, saturating at INT64_MIN/INT64_MAX."""
    if b > 0 and a > INT64_MAX - b:
        return INT64_MAX
    if b < 0 and a < INT64_MIN - b:
        return INT64_MIN
    return a + b

cdef inline int32_t add_sat(int32_t a, int32_t b) noexcept nogil:
    return sat32(<int64_t>a + b)

cdef inline int32_t sub_sat(int32_t a, int32_t b) noexcept nogil:
    return sat32(<int64_t>a - b)

cdef inline int32_t neg_sat(int32_t a) noexcept nogil:
    """-a; -INT32_MIN saturates to INT32_MAX."""
    return sat32(-(<int64_t>a))

cdef inline int32_t abs_sat(int32_t a) noexcept nogil:
    return sat32(-(<int64_t>a)) if a < 0 else a

cdef inline int64_t rshift_round(int64_t x, int s) noexcept nogil:
    """round(x / 2^s), ties half up; 0 <= s <= 63.  Cannot overflow:
    floor(x / 2^s) + (bit s-1 of x) is the same value as (x + 2^(s-1)) >> s
    without the intermediate sum."""
    if s <= 0:
        return x
    return (x >> s) + ((x >> (s - 1)) & 1)

cdef inline int32_t rshift_round32(int64_t x, int s) noexcept nogil:
    """sat32(round(x / 2^s)); 0 <= s <= 63."""
    return sat32(rshift_round(x, s))

cdef inline int32_t lshift_sat(int32_t a, int s) noexcept nogil:
    """sat32(a * 2^s); 0 <= s <= 31 (a * 2^31 fits int64)."""
    return sat32(<int64_t>a * ((<int64_t>1) << s))

cdef inline int32_t mul_q(int32_t a, int32_t b, int s) noexcept nogil:
    """sat32(round(a * b / 2^s)); 0 <= s <= 62.  Qm * Qn >> s is Q(m+n-s).
    The product is exact in int64 (|a b| <= 2^62, also for INT32_MIN^2)."""
    return sat32(rshift_round(<int64_t>a * b, s))

cdef inline int64_t div_round64(int64_t n, int64_t d) noexcept nogil:
    """round(n / d), ties half up; |n| <= 2^62, 0 < |d| < 2^32.
    d == 0 returns INT64_MAX, 0 or INT64_MIN by the sign of n (the caller's
    sat32 turns that into INT32_MAX / 0 / INT32_MIN)."""
    cdef int64_t q, r
    if d == 0:
        if n > 0:
            return INT64_MAX
        if n < 0:
            return INT64_MIN
        return 0
    if d < 0:
        n = -n
        d = -d
    q = n // d          # cdivision: truncation towards zero
    r = n - q * d
    if r < 0:           # floor division
        q -= 1
        r += d
    if 2 * r >= d:      # fractional part >= 1/2: half up
        q += 1
    return q

cdef inline int32_t div_q(int32_t a, int32_t b, int s) noexcept nogil:
    """sat32(round(a * 2^s / b)); 0 <= s <= 31.  Qm / Qn << s is Q(m-n+s).
    b == 0 saturates by the sign of a (0 / 0 = 0)."""
    return sat32(div_round64(<int64_t>a * ((<int64_t>1) << s), b))

cdef inline uint64_t isqrt64(uint64_t n) noexcept nogil:
    """floor(sqrt(n)) by the digit-by-digit (shift-subtract) method: no
    multiply, no FPU, 32 iterations."""
    cdef uint64_t res = 0
    cdef uint64_t bit = (<uint64_t>1) << 62
    while bit > n:
        bit >>= 2
    while bit != 0:
        if n >= res + bit:
            n -= res + bit
            res = (res >> 1) + bit
        else:
            res >>= 1
        bit >>= 2
    return res

cdef inline uint64_t isqrt64_round(uint64_t n) noexcept nogil:
    """Nearest integer to sqrt(n) (no ties exist for integer n)."""
    cdef uint64_t r = isqrt64(n)
    if n - r * r > r:   # n >= r^2 + r + 1  <=>  sqrt(n) > r + 1/2
        r += 1
    return r

cdef inline int32_t sqrt_q(int32_t a, int f) noexcept nogil:
    """round(sqrt(a / 2^f)) in Q(f): round(sqrt(a 2^f)); 0 <= f <= 31.
    a <= 0 returns 0 (defined, no NaN); the one result above INT32_MAX
    (a = INT32_MAX, f = 31) saturates."""
    if a <= 0:
        return 0
    return sat32(<int64_t>isqrt64_round((<uint64_t>a) << f))

# Uniform-grid tables (implemented in _fixed.pyx).  Grid node k sits at
# x = x0 + k 2^s in the input's Q-format: index = (x - x0) >> s, fraction =
# the low s bits, so no division on the target.  Inputs left of node 0 or
# right of the last node are clamped to the end value (no extrapolation).
cdef int32_t lut1(const int32_t* table, Py_ssize_t n, int32_t x, int32_t x0,
                  int s) noexcept nogil
cdef int32_t lut2(const int32_t* table, Py_ssize_t n1, Py_ssize_t n2,
                  int32_t x1, int32_t x1_0, int s1,
                  int32_t x2, int32_t x2_0, int s2) noexcept nogil
