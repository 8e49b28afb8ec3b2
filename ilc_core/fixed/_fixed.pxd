# Fixed-point primitives (kernel="q"): declarations of the portable C99
# source the target compiles, ilc_core/csrc/q_fixed.h (semantics written down
# there and in docs/fixed_point.md: int64 accumulate, round half up,
# saturate on every narrowing).  The scalar helpers are `static inline` in the
# header, so every module that cimports them inlines the target's code.
from libc.stdint cimport int32_t, int64_t, uint64_t

cdef extern from "q_fixed.h" nogil:
    int32_t q_sat32(int64_t x)
    int64_t q_sat64_add(int64_t a, int64_t b)
    int32_t q_add_sat(int32_t a, int32_t b)
    int32_t q_sub_sat(int32_t a, int32_t b)
    int32_t q_neg_sat(int32_t a)
    int32_t q_abs_sat(int32_t a)
    int64_t q_rshift_round(int64_t x, int s)
    int32_t q_rshift_round32(int64_t x, int s)
    int32_t q_lshift_sat(int32_t a, int s)
    int32_t q_mul_q(int32_t a, int32_t b, int s)
    int64_t q_div_round64(int64_t n, int64_t d)
    int32_t q_div_q(int32_t a, int32_t b, int s)
    uint64_t q_isqrt64(uint64_t n)
    uint64_t q_isqrt64_round(uint64_t n)
    int32_t q_sqrt_q(int32_t a, int f)
    int32_t q_lut1(const int32_t* table, Py_ssize_t n, int32_t x, int32_t x0, int s)
    int32_t q_lut2(const int32_t* table, Py_ssize_t n1, Py_ssize_t n2,
                   int32_t x1, int32_t x1_0, int s1,
                   int32_t x2, int32_t x2_0, int s2)
