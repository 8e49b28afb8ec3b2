"""Build the runtime objects of clutch-ilc from a `Config`.

`firmware_sim` never imports `clutch_ilc`; the mapping from config sections
onto its constructors lives here.
"""
from __future__ import annotations

from clutch_model.kernels import Kernel
from firmware_sim.plant import BenchmarkPlant

from clutch_ilc.config.loader import Config


def make_plant(cfg: Config, *, kernel: str = Kernel.F64) -> BenchmarkPlant:
    """The benchmark plant of `cfg`: [nominal] with the [plant] mismatch,
    [noise] for the measurement, [trial] for Ts and the trial length."""
    noise = cfg.noise
    return BenchmarkPlant(
        cfg.nominal_params, cfg.plant,
        Ts=cfg.trial.Ts, sigma_w=noise.sigma_w, truncate_sigmas=noise.truncate_sigmas,
        seed=noise.seed, kernel=kernel, n_ticks=cfg.trial.n_ticks,
    )
