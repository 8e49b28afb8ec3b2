"""ilc_core: the controller side of clutch-ilc, as a TCU would run it.

Sub-packages: `observer` (the state observer, SPEC §5), `laws` (the learning
laws of §6 with their gain design and schedules), `fixed` (the fixed-point
kernels and their tables: the target's arithmetic) and `csrc` (portable C
sources that the target compiles).  At this level: the reference trajectory
(§4) and the desired state along it.  Pure numerics on top of `clutch_model`:
it never imports the bus (`can`, `cantools`), a clock, threads or the
simulated ECU.
"""
from ilc_core.errors import ConfigError, DivergenceError, IlcCoreError, NonFiniteError, ShapeError

__all__ = ["ConfigError", "DivergenceError", "IlcCoreError", "NonFiniteError", "ShapeError"]
