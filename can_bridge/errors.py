"""Errors of `can_bridge`: one root, subclasses that also derive from the matching builtin."""
from __future__ import annotations


class CanBridgeError(Exception):
    """Root of every error `can_bridge` raises (a DBC it cannot use, a value it cannot send)."""


class DbcError(CanBridgeError, ValueError):
    """The DBC does not load, or uses a feature the codec does not support."""


class EncodeError(CanBridgeError, ValueError):
    """A message cannot be encoded: unknown message or signal, missing signal,
    or a value outside the DBC range.  The text is one line naming the message,
    the signal, the value and what is allowed."""


class FaultSpecError(CanBridgeError, ValueError):
    """A fault-injection spec (`can_bridge.faults.FaultSpec.parse`, `--inject`) is
    malformed: unknown key, not a number, a probability outside 0..1, a negative
    time.  The text is one line saying what is wrong and the accepted form."""
