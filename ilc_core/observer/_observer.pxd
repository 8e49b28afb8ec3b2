# C-level declarations of the fixed-step observer (SPEC §5, docs/algorithms.md §1).
#
# Contract: `observer_tick` is pure, `noexcept nogil`, allocation-free; it
# advances x[0..1] (piston, spool position [m]) by one control tick of
# `substeps` explicit-Euler sub-steps with the current u [mA] and the torque
# measurement y [N m] held, the gain read from the table at each sub-step and
# the estimate clamped to the box after each sub-step.
from clutch_model._physics cimport ClutchModel

cdef struct ObserverModel:
    ClutchModel m           # nominal model the observer runs
    const double* table     # gain table, M rows of (K_piston, K_spool) [m/s per N m]
    Py_ssize_t points       # M >= 2
    double inv_dx           # (M - 1) / x1_max [1/m]
    double x1_max           # piston clamp [m]
    double x2_max           # spool clamp |x2| <= x2_max [m]
    double h                # sub-step Ts / substeps [s]
    int substeps

cdef void gain_lookup(const ObserverModel* om, double x1, double* k1, double* k2) noexcept nogil
cdef void observer_tick(const ObserverModel* om, double* x, double u, double y) noexcept nogil
