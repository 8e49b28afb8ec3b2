"""Errors of the `clutch_ilc` application (configuration, runs, the TCU node).

One root, `ClutchIlcError`; each subclass also derives from the builtin it
refines.  `clutch_ilc.cli` turns these, and the roots of every package below
(`ERROR_ROOTS`), into one line on stderr and exit status 1.
"""
from can_bridge.errors import CanBridgeError
from clutch_model.errors import ClutchModelError
from firmware_sim.errors import FirmwareSimError
from ilc_core.errors import IlcCoreError


class ClutchIlcError(Exception):
    """Root of every error the application raises on purpose."""


class ConfigError(ClutchIlcError, ValueError):
    """A configuration file, key or command-line value is unknown, of the wrong type or impossible."""


class OutputError(ClutchIlcError, OSError):
    """A result file or folder cannot be written."""


#: every package's root: what the CLI reports as one line
ERROR_ROOTS = (ClutchIlcError, IlcCoreError, ClutchModelError, FirmwareSimError, CanBridgeError)
