"""Settings of the learning run and of the three methods (config sections
[learning], [proposed], [conventional], [plead]).  Plain dataclasses: the
config module validates them, `clutch_ilc.methods` turns them into laws."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class LearningSettings:
    iterations: int = 300          # trials per method
    fast_fill_ma: float = 400.0    # initial input u_0 = clutch_ilc.profiles.configured_fill_profile
    fast_fill_s: float = 0.020
    hold_ma: float = 185.0
    ramp_rate_ma_s: float = 1400.0


@dataclass(frozen=True)
class ProposedSettings:
    """Paper eq. 6.

    variant = "literal": the §3.1 gains of the designer (G0y, G1y, G2x at their
    bounds), the errors Q-filtered at error_cutoff_hz, nothing else.
    variant = "scheduled" (default, docs/results.md): torque terms on the
    whole trial, G0y = G0y_after after contact and G0y_after x
    before_contact_scale before (blended over contact_blend_s), G1y = G0y x
    lead_s (the derivative term acts as a phase lead of lead_s), G2y and the
    state terms G0x, G1x, G2x as given (constant over the trial), and a zero-phase Q-filter on the update at
    update_cutoff_hz (0: none).
    """

    variant: str = "scheduled"
    G0y_after: float = 0.02          # [mA/(N m)]
    lead_s: float = 0.08             # G1y / G0y [s]
    before_contact_scale: float = 0.6
    contact_blend_s: float = 0.005
    G2y: float = 0.0                 # [mA/(N m/s^2)], the second derivative of the torque error
    G0x: float = 0.0                 # [mA/m]
    G1x: float = 0.0                 # [mA/(m/s)]
    G2x: float = 0.0                 # [mA/(m/s^2)]
    error_cutoff_hz: float = 50.0    # Q-filter on the errors before differentiation
    update_cutoff_hz: float = 100.0  # zero-phase Q-filter on the update (0: off)


@dataclass(frozen=True)
class ConventionalSettings:
    """Ahn et al. (paper §4.2.3): s2 = 1 / L_g L_f h(x_hat), |s2| <= s2_cap."""

    s0: float = 0.0
    s1: float = 0.0
    s2_cap: float = 1e-4             # [mA/(N m/s^2)]
    error_cutoff_hz: float = 50.0
    update_cutoff_hz: float = 0.0    # 0: the literal law (no Q on the update)


@dataclass(frozen=True)
class PleadSettings:
    """Bristow et al. P-type with lead: u+ = Q[u + L e(t + d)]."""

    L: float = 0.1                   # [mA/(N m)]
    lead_ticks: int = 20
    cutoff_hz: float = 10.0          # Q on the update and on the error
