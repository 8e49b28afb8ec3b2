"""The benchmark plant behind the simulated clutch ECU (SPEC §3): Python layer.

`BenchmarkPlant` validates inputs, owns the buffers and the noise generator,
and dispatches to one of two engines chosen by `kernel`:

- "f64": `firmware_sim._plant.CompiledPlant`, the `noexcept nogil` kernel;
- "oracle": `firmware_sim.reference_plant.ReferencePlant`, plain NumPy.

Time line of a trial: tick k covers [t_k, t_k + Ts), t_k = k Ts.  Every signal
of tick k is sampled at its start t_k, before the current of tick k acts; then
the plant integrates the tick with that current held.  The measurement is
y_k = tau_sens(t_k) + w_k, w_k Gaussian with std sigma_w truncated at
+-truncate_sigmas sigma_w (by redrawing).

Noise (SPEC §3): trial i (1-based, the number `TCU_TrialCtrl` carries) draws
from its own generator `numpy.random.default_rng([seed, i])`, the whole
trial's noise in one vectorised call at its start.  So a run is reproducible
for a seed, any trial can be replayed alone (`reset(trial=i)`), and an ECU in
another process or a resumed run draws the same noise.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from clutch_model.kernels import Kernel, parse_kernel
from firmware_sim.errors import PlantConfigError, PlantInputError
from clutch_model.params import ClutchParams

from firmware_sim import _plant
from firmware_sim.reference_plant import ReferencePlant
from firmware_sim.settings import PlantSettings, plant_params

KERNELS = (Kernel.F64, Kernel.ORACLE)


class TickSample(NamedTuple):
    """Signals of one tick, sampled at its start t_k.

    t [s]; torque_meas y_k [N m] (sensor output + noise: what the TCU gets);
    bench-only: torque_true h(x_p) [N m], piston_pos x_p [m],
    chamber_pressure P_p [Pa], spool_pos x_s [m].
    """

    t: float
    torque_meas: float
    torque_true: float
    piston_pos: float
    chamber_pressure: float
    spool_pos: float


@dataclass(frozen=True)
class TrialRecord:
    """One whole trial; every array has shape (N,), entry k sampled at t_k.

    t [s]; torque_meas [N m]; bench-only: torque_true [N m], piston_pos [m],
    chamber_pressure [Pa], spool_pos [m].
    """

    t: np.ndarray
    torque_meas: np.ndarray
    torque_true: np.ndarray
    piston_pos: np.ndarray
    chamber_pressure: np.ndarray
    spool_pos: np.ndarray

    def __len__(self) -> int:
        return self.t.shape[0]


def truncated_gaussian(rng: np.random.Generator, sigma: float, truncate_sigmas: float,
                       n: int) -> np.ndarray:
    """n samples of a zero-mean Gaussian of std `sigma`, truncated at
    +-truncate_sigmas sigma by rejection (out-of-range samples are redrawn).

    Returns shape (n,) in the unit of `sigma`; exactly zero when sigma == 0
    (the generator is still advanced, so seeds line up across sigma values).
    """
    w = rng.standard_normal(n)
    outside = np.abs(w) > truncate_sigmas
    while outside.any():
        w[outside] = rng.standard_normal(int(outside.sum()))
        outside = np.abs(w) > truncate_sigmas
    if sigma == 0.0:
        return np.zeros(n)
    return sigma * w


def _as_current(current, name: str = "current") -> np.ndarray:
    arr = np.asarray(current)
    if arr.dtype.kind not in "fiu":
        raise PlantInputError(f"{name} must be real numbers [mA], got dtype {arr.dtype}")
    if arr.ndim != 1 or arr.shape[0] == 0:
        raise PlantInputError(f"{name} must have shape (N,) with N >= 1, got {arr.shape}")
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise PlantInputError(f"{name} must be finite, got a non-finite value at tick "
                         f"{int(np.flatnonzero(~np.isfinite(arr))[0])}")
    return arr


class BenchmarkPlant:
    """The simulated clutch: the plant the ECU integrates, one tick at a time or per trial.

    Parameters
    ----------
    params : ClutchParams
        The *nominal* parameters (config [nominal]); the plant applies the
        mismatch of `settings` to them (see `settings.plant_params`).  The
        plant's own set is `self.params`.
    settings : PlantSettings
        Mismatch factors and unmodelled effects (config [plant]).
    Ts : float
        Control tick [s], > 0.
    sigma_w : float
        Std of the torque measurement noise [N m], >= 0 (0: no noise).
    truncate_sigmas : float
        Truncation of the noise at +- this many sigma_w, > 0.
    seed : int
        Seed of the run's noise: trial i draws from `default_rng([seed, i])`.
    kernel : "f64" | "oracle" (`clutch_model.kernels.Kernel`)
        Which engine integrates; both give the same result to ~1e-9.
    n_ticks : int
        Ticks per trial: how much noise `reset()` draws when not told
        (default 400, SPEC §4).  A trial stepped beyond it continues with
        freshly drawn blocks of the same size.
    """

    def __init__(self, params: ClutchParams, settings: PlantSettings, *, Ts: float,
                 sigma_w: float, truncate_sigmas: float, seed: int,
                 kernel: str = Kernel.F64, n_ticks: int = 400):
        kernel = parse_kernel(kernel, KERNELS, PlantConfigError, "plant")
        for name, value, ok, rule in (
            ("Ts", Ts, lambda v: v > 0, "must be > 0"),
            ("sigma_w", sigma_w, lambda v: v >= 0, "must be >= 0"),
            ("truncate_sigmas", truncate_sigmas, lambda v: v > 0, "must be > 0"),
        ):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise PlantConfigError(f"{name} = {value!r}: must be a finite number")
            if not ok(value):
                raise PlantConfigError(f"{name} = {value!r}: {rule}")
        if isinstance(settings.substeps, bool) or not isinstance(settings.substeps, int) \
                or settings.substeps < 1:
            raise PlantConfigError(f"[plant] substeps = {settings.substeps!r}: must be an integer >= 1")
        if isinstance(n_ticks, bool) or not isinstance(n_ticks, int) or n_ticks < 1:
            raise PlantConfigError(f"n_ticks = {n_ticks!r}: must be an integer >= 1")
        self.nominal_params = params
        self.params = plant_params(params, settings)
        self.settings = settings
        self.Ts = float(Ts)
        self.sigma_w = float(sigma_w)
        self.truncate_sigmas = float(truncate_sigmas)
        self.seed = seed
        self.kernel = kernel
        self.n_ticks = n_ticks
        self._rng = None
        engine_cls = _plant.CompiledPlant if kernel is Kernel.F64 else ReferencePlant
        self._engine = engine_cls(self.params, settings, self.Ts)
        self._tick = 0
        self._noise = np.zeros(0)
        #: 1-based number of the present trial (0 before the first `reset`)
        self.trial = 0
        self.reset()

    # ---- trial life cycle ----
    def reset(self, n_ticks: int | None = None, *, trial: int | None = None) -> None:
        """Start trial `trial` (1-based; default: the next one): initial state
        (SPEC §3), tick 0, and the noise of its `n_ticks` ticks (default
        `self.n_ticks`) drawn in one call from `default_rng([seed, trial])`."""
        n = self.n_ticks if n_ticks is None else n_ticks
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise PlantInputError(f"n_ticks = {n!r}: must be an integer >= 1")
        i = self.trial + 1 if trial is None else trial
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or i < 1:
            raise PlantInputError(f"trial = {i!r}: must be an integer >= 1")
        self._engine.reset_state()
        self._tick = 0
        self.trial = int(i)
        self._rng = np.random.default_rng([self.seed, self.trial])
        self._noise = self._draw_noise(int(n))

    def _draw_noise(self, n: int) -> np.ndarray:
        return truncated_gaussian(self._rng, self.sigma_w, self.truncate_sigmas, n)

    @property
    def tick_index(self) -> int:
        """Index k of the next tick `step()` will sample."""
        return self._tick

    @property
    def state(self) -> np.ndarray:
        """Copy of X = (x_p [m], x_s [m], v_s [m/s], P_fb [Pa], tau_sens [N m]), shape (5,)."""
        return self._engine.state

    @state.setter
    def state(self, value) -> None:
        value = np.asarray(value, dtype=np.float64)
        if value.shape != (5,) or not np.all(np.isfinite(value)):
            raise PlantInputError(f"plant state must be 5 finite values, got shape {value.shape}")
        self._engine.state = value

    @property
    def noise(self) -> np.ndarray:
        """The current trial's noise drawn so far, shape (>= N,) [N m] (a copy)."""
        return self._noise.copy()

    # ---- running ----
    def step(self, current_ma: float) -> TickSample:
        """Sample tick k at its start, then integrate it under `current_ma` [mA] held.

        Cheap enough for a real-time ECU loop: under 10 us per tick compiled.
        """
        u = float(current_ma)
        if not math.isfinite(u):
            raise PlantInputError(f"current_ma = {current_ma!r}: must be finite")
        k = self._tick
        if k >= self._noise.shape[0]:
            self._noise = np.concatenate([self._noise, self._draw_noise(self.n_ticks)])
        torque_sensor, torque_true, piston_pos, pressure, spool_pos = self._engine.sample()
        self._engine.tick(u)
        self._tick = k + 1
        return TickSample(k * self.Ts, torque_sensor + float(self._noise[k]), torque_true,
                          piston_pos, pressure, spool_pos)

    def run_trial(self, current) -> TrialRecord:
        """Run one whole trial under `current`, shape (N,) [mA], entry k held over tick k.

        A trial always starts from the initial state: if the present trial
        has not started (tick 0, right after construction or `reset(N)`) and
        its noise covers N ticks, that trial is run; otherwise `reset(N)`
        starts a new one first.  So N `step()` calls after `reset(N)` and
        `run_trial` give the same record.  The plant is left at tick N.
        """
        u = _as_current(current)
        n = u.shape[0]
        if self._tick != 0 or self._noise.shape[0] != n:
            self.reset(n)
        else:
            self._engine.reset_state()  # even if `state` was set since reset()
        noise = np.ascontiguousarray(self._noise[:n])
        out = [np.empty(n) for _ in range(5)]
        self._engine.run(u, noise, *out)
        self._tick = n
        return TrialRecord(np.arange(n) * self.Ts, *out)
