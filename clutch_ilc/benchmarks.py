"""Performance benchmarks behind `clutch-ilc bench`.

A benchmark is a function returning a dict of numbers, registered under a key
with `@benchmark("key")`; `run_all()` runs them in registration order.  To add
one, write the function in this module (or in a module imported here) and
decorate it: the CLI needs no change.  Keep each under a few seconds.

Timing uses `time.perf_counter_ns`; every figure is a median, so a stray
scheduler hiccup does not move it.
"""
from __future__ import annotations

import time
from typing import Callable

import numpy as np

BenchmarkFn = Callable[[], dict]

#: key -> benchmark function, in registration order.
REGISTRY: dict[str, BenchmarkFn] = {}


def benchmark(key: str) -> Callable[[BenchmarkFn], BenchmarkFn]:
    """Register `fn` under `key` (a key names the quantity and its unit)."""
    def register(fn: BenchmarkFn) -> BenchmarkFn:
        if key in REGISTRY:
            raise ValueError(f"benchmark key {key!r} registered twice")
        REGISTRY[key] = fn
        return fn
    return register


def run_all(keys: list[str] | None = None) -> dict[str, dict]:
    """Run the benchmarks named in `keys` (default: all) and return {key: result}."""
    names = list(REGISTRY) if keys is None else keys
    unknown = [k for k in names if k not in REGISTRY]
    if unknown:
        raise KeyError(f"unknown benchmark {', '.join(unknown)} (known: {', '.join(REGISTRY)})")
    return {k: REGISTRY[k]() for k in names}


def _median_step_ns(plant, current: np.ndarray) -> float:
    """Median wall time of one `plant.step()` over a trial under `current` [ns]."""
    times = np.empty(current.shape[0])
    clock = time.perf_counter_ns
    plant.reset(current.shape[0])
    for k, u in enumerate(current.tolist()):
        t0 = clock()
        plant.step(u)
        times[k] = clock() - t0
    return float(np.median(times))


@benchmark("plant_tick_ns")
def plant_tick_ns() -> dict:
    """Median ns per control tick of the benchmark plant (`BenchmarkPlant.step`,
    10 RK4 sub-steps), compiled kernel vs NumPy oracle, under the default
    fill profile.  Compiled: median over 20 trials of the per-trial median of
    400 ticks; oracle: one trial of 200 ticks (~1 s)."""
    from firmware_sim.plant import BenchmarkPlant

    from .config import load_config
    from .profiles import fill_profile

    cfg = load_config()
    n, Ts = cfg.trial.n_ticks, cfg.trial.Ts
    current = fill_profile(np.arange(n) * Ts)
    result = {}
    for kernel, trials, ticks in (("compiled", 20, n), ("oracle", 1, min(n, 200))):
        plant = BenchmarkPlant(cfg.nominal_params, cfg.plant, Ts=Ts, sigma_w=0.0,
                               truncate_sigmas=3.0, seed=0, kernel=kernel)
        result[kernel] = float(np.median([_median_step_ns(plant, current[:ticks])
                                          for _ in range(trials)]))
    return result
