"""Exceptions of clutch-ilc.

One root, `ClutchIlcError`; each subclass also derives from the builtin it
refines, so callers can catch either.  The CLI turns any of them into one line
on stderr and a non-zero exit.
"""


class ClutchIlcError(Exception):
    """Root of every error raised on purpose by clutch-ilc."""


class ConfigError(ClutchIlcError, ValueError):
    """A configuration value is unknown, of the wrong type or physically impossible."""


class ShapeError(ClutchIlcError, ValueError):
    """An array argument has the wrong shape or dtype."""


class DivergenceError(ClutchIlcError, ArithmeticError):
    """A numerical procedure left its valid range (e.g. a non-finite state)."""


class OutputError(ClutchIlcError, OSError):
    """A result file or folder cannot be written."""
