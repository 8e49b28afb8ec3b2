# cython: language_level=3
"""Python-callable wrappers of the fixed-point primitives, which are C99 in
ilc_core/csrc/q_fixed.h/.c (the target's source, declared in `_fixed.pxd`).

The wrappers exist for tests, golden vectors and table generation: they take
Python ints, check the domain of the kernel (shift counts, table shapes) and
raise `ValueError` outside it, so the kernels themselves never need to.
`ilc_core.fixed.fixed_reference` is the exact-integer oracle they are tested
against.
"""
from libc.stdint cimport int32_t, int64_t, uint64_t

import numpy as np

I32_MAX = 2**31 - 1
I32_MIN = -2**31


# ---------------------------------------------------------------------------
# Python wrappers: domain checks here, never in the kernels.

cdef inline void _shift_range(int s, int lo, int hi) except *:
    if s < lo or s > hi:
        raise ValueError(f"shift {s} outside [{lo}, {hi}]")


def py_sat32(x):
    """Saturate a Python int (within int64) to int32."""
    return q_sat32(<int64_t>x)

def py_sat64_add(a, b):
    return q_sat64_add(<int64_t>a, <int64_t>b)

def py_add_sat(int32_t a, int32_t b):
    return q_add_sat(a, b)

def py_sub_sat(int32_t a, int32_t b):
    return q_sub_sat(a, b)

def py_neg_sat(int32_t a):
    return q_neg_sat(a)

def py_abs_sat(int32_t a):
    return q_abs_sat(a)

def py_rshift_round(x, int s):
    """round(x / 2^s) half up, x an int64; 0 <= s <= 63."""
    _shift_range(s, 0, 63)
    return q_rshift_round(<int64_t>x, s)

def py_rshift_round32(x, int s):
    _shift_range(s, 0, 63)
    return q_rshift_round32(<int64_t>x, s)

def py_lshift_sat(int32_t a, int s):
    _shift_range(s, 0, 31)
    return q_lshift_sat(a, s)

def py_mul_q(int32_t a, int32_t b, int s):
    _shift_range(s, 0, 62)
    return q_mul_q(a, b, s)

def py_div_round64(n, d):
    if abs(n) > (1 << 62) or abs(d) >= (1 << 32):
        raise ValueError("div_round64 needs |n| <= 2^62 and |d| < 2^32")
    return q_div_round64(<int64_t>n, <int64_t>d)

def py_div_q(int32_t a, int32_t b, int s):
    _shift_range(s, 0, 31)
    return q_div_q(a, b, s)

def py_isqrt64(n):
    if n < 0 or n >= (1 << 64):
        raise ValueError("isqrt64 needs 0 <= n < 2^64")
    return q_isqrt64(<uint64_t>n)

def py_isqrt64_round(n):
    if n < 0 or n >= (1 << 64):
        raise ValueError("isqrt64_round needs 0 <= n < 2^64")
    return q_isqrt64_round(<uint64_t>n)

def py_sqrt_q(int32_t a, int f):
    _shift_range(f, 0, 31)
    return q_sqrt_q(a, f)


def _as_table(table, int ndim):
    t = np.ascontiguousarray(table)
    if t.dtype != np.int32 or t.ndim != ndim or t.size == 0:
        raise ValueError(f"table must be a non-empty {ndim}-D int32 array")
    return t


def py_lut1(table, x, int32_t x0, int s):
    """Interpolate a 1-D int32 table at int32 input(s) x (scalar or array)."""
    _shift_range(s, 0, 30)
    cdef int32_t[::1] t = _as_table(table, 1)
    xa = np.asarray(x, dtype=np.int64)
    if np.any(xa < I32_MIN) or np.any(xa > I32_MAX):
        raise ValueError("x outside int32")
    cdef int32_t[::1] xv = np.ascontiguousarray(xa.ravel(), dtype=np.int32)
    out = np.empty(xv.shape[0], dtype=np.int32)
    cdef int32_t[::1] ov = out
    cdef Py_ssize_t k, n = t.shape[0]
    with nogil:
        for k in range(xv.shape[0]):
            ov[k] = q_lut1(&t[0], n, xv[k], x0, s)
    return out.reshape(xa.shape) if xa.ndim else int(out[0])


def py_lut2(table, x1, x2, int32_t x1_0, int s1, int32_t x2_0, int s2):
    """Bilinear interpolation of a 2-D int32 table at int32 inputs (broadcast)."""
    _shift_range(s1, 0, 31)
    _shift_range(s2, 0, 31)
    if s1 + s2 > 31:
        raise ValueError("lut2 needs s1 + s2 <= 31")
    cdef int32_t[:, ::1] t = _as_table(table, 2)
    a1, a2 = np.broadcast_arrays(np.asarray(x1, dtype=np.int64), np.asarray(x2, dtype=np.int64))
    for a in (a1, a2):
        if np.any(a < I32_MIN) or np.any(a > I32_MAX):
            raise ValueError("x outside int32")
    cdef int32_t[::1] v1 = np.ascontiguousarray(a1.ravel(), dtype=np.int32)
    cdef int32_t[::1] v2 = np.ascontiguousarray(a2.ravel(), dtype=np.int32)
    out = np.empty(v1.shape[0], dtype=np.int32)
    cdef int32_t[::1] ov = out
    cdef Py_ssize_t k, n1 = t.shape[0], n2 = t.shape[1]
    with nogil:
        for k in range(v1.shape[0]):
            ov[k] = q_lut2(&t[0, 0], n1, n2, v1[k], x1_0, s1, v2[k], x2_0, s2)
    return out.reshape(a1.shape) if a1.ndim else int(out[0])
