"""Settings of the benchmark plant (SPEC §3): what the simulated ECU knows
and the controller never sees."""
from __future__ import annotations

import math
from dataclasses import dataclass

from ilc_core.params import ClutchParams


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
