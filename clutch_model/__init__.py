"""clutch_model: the wet-clutch physics both sides share (SPEC §1-§2).

The parameters (`ClutchParams`, `NOMINAL`), the model equations as a NumPy
oracle (`ClutchModel`) and as compiled kernels (`_physics`, cimported by the
observer, the laws and the simulated ECU's plant), and a nominal-model
simulation for tests.  It imports only NumPy/SciPy: the TCU's core
(`ilc_core`) and the simulated ECU (`firmware_sim`) both import it and never
each other.
"""
from clutch_model.errors import ClutchModelError, NonFiniteError, ParameterError, ShapeError
from clutch_model.model import ClutchModel
from clutch_model.params import NOMINAL, SPOOL_TRAVEL, ClutchParams

__all__ = ["ClutchModel", "ClutchModelError", "ClutchParams", "NOMINAL", "NonFiniteError", "ParameterError",
           "SPOOL_TRAVEL", "ShapeError"]
