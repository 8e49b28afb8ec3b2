"""Physical parameters of the wet-clutch model (SPEC §1).

`ClutchParams` holds one consistent parameter set: the nominal one the
controller knows, or the perturbed one of the benchmark plant.  Units are SI,
except the solenoid current offset `I_0` in mA (K_mag is in N/mA).

The three plant-only terms `k_rs`, `c_p` and `sq_factor` enter the piston
force balance (SPEC §3); for the nominal model they are 0, 0 and 1, so one set
of model functions serves both the controller and the plant.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields


@dataclass(frozen=True)
class ClutchParams:
    K_mag: float = 1.745e-2   # solenoid gain [N/mA]
    c_s: float = 27.77        # spool damping [N s/m]
    k_s: float = 600.0        # spool return spring [N/m]
    c_q: float = 0.7          # flow coefficient [-]
    r_n: float = 4.5e-3       # notch radius [m]
    rho: float = 827.0        # oil density [kg/m^3]
    P_s: float = 16.7e5       # supply pressure, gauge [Pa]
    A_p: float = 4981e-6      # piston area [m^2]
    A_f: float = 4053e-6      # friction lining area [m^2]
    F_s: float = 593.3        # piston return spring force [N]
    mu_f: float = 0.1192      # asperity friction coefficient [-]
    mu_v: float = 30.8e-3     # oil dynamic viscosity [Pa s]
    N_c: float = 8.0          # number of clutch faces [-]
    R_eff: float = 0.07758    # effective torque radius [m]
    R_o: float = 0.08315      # outer lining radius [m]
    R_i: float = 0.07174      # inner lining radius [m]
    E: float = 10e6           # lining Young's modulus [Pa]
    N_asp: float = 3e7        # asperity density [m^-2]
    beta: float = 5e-4        # asperity tip radius [m]
    sigma: float = 6e-6       # RMS roughness [m]
    # chosen (SPEC §1: the paper uses the symbol, gives no value)
    A_s: float = 1.2e-5       # spool feedback-chamber area [m^2]
    x_s0: float = 1.0e-3      # spool spring pre-compression [m]
    I_0: float = 50.0         # solenoid current offset [mA]
    x_pz0: float = 1.6e-3     # piston position at zero nominal separation [m]
    dw: float = 40.0          # slip speed during the fill [rad/s]
    P_t: float = 0.0          # tank pressure, gauge [Pa]
    k_g: float = 0.02         # groove factor on the squeeze film [-]
    # plant-only force-balance terms (SPEC §3); neutral for the nominal model
    k_rs: float = 0.0         # extra piston return-spring rate [N/m]
    c_p: float = 0.0          # piston seal damping [N s/m]
    sq_factor: float = 1.0    # multiplier on the squeeze-film damping [-]

    # ---- derived quantities (SPEC §1 "Derived") ----
    @property
    def C_Q(self) -> float:
        """Flow coefficient 4 c_q sqrt(r_n / rho) [m^1/2 ... SI]."""
        return 4.0 * self.c_q * math.sqrt(self.r_n / self.rho)

    @property
    def g(self) -> float:
        """Input gain of the spool velocity, K_mag / c_s [m/s per mA]."""
        return self.K_mag / self.c_s

    @property
    def x_contact(self) -> float:
        """Contact position x_pz0 - 3 sigma N_c [m] (SPEC §4)."""
        return self.x_pz0 - 3.0 * self.sigma * self.N_c

    def replace(self, **changes: float) -> "ClutchParams":
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


NOMINAL = ClutchParams()

#: spool travel limit of the valve [m] (SPEC §3 end stops; the observer clamps to it)
SPOOL_TRAVEL = 0.5e-3

#: Names of the physical parameters, in declaration order.
PARAM_NAMES = tuple(f.name for f in fields(ClutchParams))
