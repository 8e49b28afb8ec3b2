"""The kernel choice, one enum for every package (`kernel=` arguments).

    F64     the compiled float64 kernel (Cython over C)
    Q       the target's arithmetic: fixed point (Q-formats, saturating)
    ORACLE  the NumPy / plain-Python reference the tests compare against
    F32     the target's float32 arithmetic (norm-optimal, which has no
            fixed-point version; ilc_core/csrc/f32_norm_optimal.c)

A component accepts a subset (the plant, for instance, has no fixed-point
version: SPEC §3 is the bench's physics, not the TCU's) and says which with
`parse_kernel`.  `Kernel` is a `str` enum: `Kernel.F64 == "f64"`, and it
prints and serialises as its value.
"""
from __future__ import annotations

from enum import Enum
from typing import Iterable


class Kernel(str, Enum):
    F64 = "f64"
    Q = "q"
    ORACLE = "oracle"
    F32 = "f32"

    def __str__(self) -> str:
        return self.value

    def __format__(self, spec: str) -> str:
        return format(self.value, spec)


def parse_kernel(value, allowed: Iterable[Kernel], error: type[Exception], what: str) -> Kernel:
    """`value` as a `Kernel` if it names one of `allowed`, else `error` (one line naming `what`)."""
    allowed = tuple(allowed)
    try:
        kernel = Kernel(value)
    except ValueError:
        kernel = None
    if kernel not in allowed:
        raise error(f"{what} kernel must be one of {', '.join(k.value for k in allowed)}, got {value!r}")
    return kernel
