"""Errors of `clutch_model`: one root, subclasses that also derive from the matching builtin."""


class ClutchModelError(Exception):
    """Root of every error `clutch_model` raises on purpose."""


class ParameterError(ClutchModelError, ValueError):
    """A model parameter or a simulation setting is unknown, of the wrong type or impossible."""


class ShapeError(ClutchModelError, ValueError):
    """An array argument has the wrong shape or dtype."""


class NonFiniteError(ClutchModelError, ValueError):
    """An array argument holds NaN or infinity."""
