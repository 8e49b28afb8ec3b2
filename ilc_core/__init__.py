"""ilc_core: the controller side of clutch-ilc, as a TCU would run it.

Pure numerics: the nominal wet-clutch model (SPEC §2), the reference
trajectory (§4), the state observer (§5) and the learning laws (§6), each as
a compiled kernel with a NumPy reference implementation.  It never imports
the bus (`can`, `cantools`), a clock or threads.
"""
from .errors import ClutchIlcError, ConfigError, DivergenceError, ShapeError
from .params import NOMINAL, ClutchParams

__all__ = ["ClutchIlcError", "ConfigError", "DivergenceError", "ShapeError", "NOMINAL", "ClutchParams"]
