"""Errors of `ilc_core`, the controller's core.

One root, `IlcCoreError`; each subclass also derives from the builtin it
refines, so callers can catch either.  The CLI turns any of them into one line
on stderr and a non-zero exit.
"""


class IlcCoreError(Exception):
    """Root of every error `ilc_core` raises on purpose."""


class ConfigError(IlcCoreError, ValueError):
    """A setting of the observer, the reference or a law is unknown, of the wrong type or impossible."""


class ShapeError(IlcCoreError, ValueError):
    """An array argument has the wrong shape or dtype."""


class NonFiniteError(IlcCoreError, ValueError):
    """An array argument (a stored trial) holds NaN or infinity."""


class DivergenceError(IlcCoreError, ArithmeticError):
    """A numerical procedure left its valid range (e.g. a non-finite state)."""
