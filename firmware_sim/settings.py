"""Settings of the benchmark plant (SPEC §3): what the simulated ECU knows
and the controller never sees."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from firmware_sim.errors import PlantConfigError
from clutch_model.params import ClutchParams


@dataclass(frozen=True)
class PlantSettings:
    # parameter mismatch: plant value = nominal value x factor
    K_mag_factor: float = 1.04
    c_s_factor: float = 1.10
    F_s_factor: float = 1.03
    mu_f_factor: float = 0.95
    x_pz0_factor: float = 1.01
    sigma_factor: float = 1.05
    I_0_offset_ma: float = 5.0       # plant I_0 = nominal I_0 + offset [mA]
    # unmodelled effects (chosen)
    m_s: float = 5e-3                # spool mass [kg]
    k_ff: float = 0.10               # flow (jet) force coefficient [-]
    tau_fb: float = 2e-3             # feedback-orifice lag [s]
    k_rs: float = 2.0e4              # piston return-spring rate [N/m]
    c_p: float = 300.0               # piston seal damping [N s/m]
    sq_factor: float = 1.3           # squeeze-film multiplier [-]
    x_s_max: float = 0.5e-3          # spool end stop |x_s| <= x_s_max [m]
    sensor_cutoff_hz: float = 200.0  # torque sensor first-order lag [Hz]
    substeps: int = 10               # RK4 sub-steps per control tick

    @property
    def tau_sens(self) -> float:
        """Torque-sensor time constant 1 / (2 pi f_c) [s]."""
        return 1.0 / (2.0 * math.pi * self.sensor_cutoff_hz)


def plant_params(nominal: ClutchParams, s: PlantSettings) -> ClutchParams:
    """The plant's parameter set: nominal x mismatch factors, plus the
    plant-only force-balance terms (k_rs, c_p, 1.3 x squeeze film)."""
    return nominal.replace(
        K_mag=nominal.K_mag * s.K_mag_factor,
        c_s=nominal.c_s * s.c_s_factor,
        F_s=nominal.F_s * s.F_s_factor,
        mu_f=nominal.mu_f * s.mu_f_factor,
        x_pz0=nominal.x_pz0 * s.x_pz0_factor,
        sigma=nominal.sigma * s.sigma_factor,
        I_0=nominal.I_0 + s.I_0_offset_ma,
        k_rs=s.k_rs,
        c_p=s.c_p,
        sq_factor=s.sq_factor,
    )


#: SPEC §9: the mismatch factors a campaign variant scatters, in the order of
#: its draw r[0..5]; r[6] moves the current offset.
VARIANT_FACTORS = ("K_mag_factor", "c_s_factor", "F_s_factor", "mu_f_factor", "x_pz0_factor",
                   "sigma_factor")


def plant_variant(base: PlantSettings, *, spread: float, campaign_seed: int, variant: int,
                  I_0_nominal: float) -> PlantSettings:
    """Plant variant `variant` of a robustness campaign (SPEC §9).

    r = default_rng([1, campaign_seed, variant]).uniform(-1, 1, 7); each factor
    of `VARIANT_FACTORS` becomes base factor x (1 + spread r[m]), the current
    offset base offset + 2 spread I_0_nominal r[6] [mA]; every other setting is
    `base`'s.  With the default `base` (SPEC §3) these are SPEC §9's values.

    spread : relative half-width of the scatter, in [0, 1) [-].
    campaign_seed, variant : non-negative integers (S and j of SPEC §9).
    I_0_nominal : the nominal solenoid current offset [mA].
    """
    if isinstance(spread, bool) or not isinstance(spread, (int, float)) or not 0.0 <= spread < 1.0:
        raise PlantConfigError(f"spread = {spread!r}: must lie in [0, 1) (factors stay positive)")
    for name, value in (("campaign seed", campaign_seed), ("variant", variant)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
            raise PlantConfigError(f"{name} = {value!r}: must be an integer >= 0")
    r = np.random.default_rng([1, int(campaign_seed), int(variant)]).uniform(-1.0, 1.0, size=7)
    values = {name: getattr(base, name) * (1.0 + spread * float(r[m]))
              for m, name in enumerate(VARIANT_FACTORS)}
    values["I_0_offset_ma"] = base.I_0_offset_ma + 2.0 * spread * I_0_nominal * float(r[6])
    return dataclasses.replace(base, **values)
