"""Nominal (control-oriented) wet-clutch model, SPEC §2: NumPy reference.

This is the oracle the compiled kernels in `_physics.pyx` are tested against,
and the convenient vectorised API for design-time work (reference trajectory,
gain design, tables for the fixed-point kernel).

State x = (x1, x2) = (piston position [m], spool position [m]); input u = I
[mA]; output y = clutch torque [N m] = h(x1); control state z = x1.

All functions accept scalars or arrays and broadcast.
"""
from __future__ import annotations

import math

import numpy as np
from scipy import special

from clutch_model.params import NOMINAL, ClutchParams

SQRT_PI = math.sqrt(math.pi)
SQRT_2 = math.sqrt(2.0)


class ClutchModel:
    """Model functions of one parameter set (nominal by default).

    Parameters
    ----------
    params : ClutchParams
        Physical parameters; the plant-only terms k_rs, c_p, sq_factor are
        honoured by the force balance, so the same class evaluates the
        benchmark plant's algebra too.
    """

    def __init__(self, params: ClutchParams = NOMINAL):
        self.p = params
        p = params
        self.K_F = math.sqrt(math.pi / 2) * p.E * p.N_asp * p.beta * p.sigma * p.A_f
        self.visc = p.mu_v * p.A_f * p.R_eff * p.dw
        ro2, ri2 = p.R_o**2, p.R_i**2
        geo = ro2**2 - ri2**2 - (ro2 - ri2) ** 2 / math.log(p.R_o / p.R_i)
        self.sq_coef = p.k_g * 1.5 * math.pi * p.mu_v * geo / p.N_c
        self.C_Q = p.C_Q
        self.g = p.g

    # ---- clutch algebra (eqs. 12-16) ----
    def _zeta_a(self, x1):
        zeta = (self.p.x_pz0 - np.asarray(x1, dtype=float)) / self.p.N_c
        return zeta, zeta / (SQRT_2 * self.p.sigma)

    def contact_force(self, x1):
        """F_c(x1) [N], stable for large separations via erfcx."""
        zeta, a = self._zeta_a(x1)
        # exp(-a^2) [1 - sqrt(pi) a erfcx(a)] for a >= 0; direct for a < 0
        pos = np.exp(-a * a) * (1.0 - SQRT_PI * a * special.erfcx(np.maximum(a, 0.0)))
        neg = np.exp(-a * a) - SQRT_PI * a * special.erfc(a)
        return self.K_F * np.maximum(np.where(a >= 0, pos, neg), 0.0)

    def contact_force_d1(self, x1):
        _, a = self._zeta_a(x1)
        return self.K_F * math.sqrt(math.pi / 2) * special.erfc(a) / (self.p.sigma * self.p.N_c)

    def contact_force_d2(self, x1):
        _, a = self._zeta_a(x1)
        return self.K_F * np.exp(-a * a) / (self.p.sigma**2 * self.p.N_c**2)

    def film_thickness(self, x1):
        """Average film thickness zbar(x1) [m] (eq. 13)."""
        zeta, a = self._zeta_a(x1)
        return 0.5 * zeta * special.erfc(-a) + self.p.sigma / math.sqrt(2 * math.pi) * np.exp(-a * a)

    def film_thickness_d1(self, x1):
        _, a = self._zeta_a(x1)
        return -0.5 * special.erfc(-a) / self.p.N_c

    def film_thickness_d2(self, x1):
        _, a = self._zeta_a(x1)
        return np.exp(-a * a) / (math.sqrt(2 * math.pi) * self.p.sigma * self.p.N_c**2)

    def torque(self, x1):
        """Clutch torque h(x1) [N m] (eq. 16)."""
        p = self.p
        return p.R_eff * p.N_c * (p.mu_f * self.contact_force(x1) + self.visc / self.film_thickness(x1))

    def torque_d1(self, x1):
        """dh/dx1 [N m / m]."""
        p = self.p
        zb = self.film_thickness(x1)
        return p.R_eff * p.N_c * (p.mu_f * self.contact_force_d1(x1) - self.visc * self.film_thickness_d1(x1) / zb**2)

    def torque_d2(self, x1):
        """d2h/dx1^2 [N m / m^2]."""
        p = self.p
        zb = self.film_thickness(x1)
        d1 = self.film_thickness_d1(x1)
        d2 = self.film_thickness_d2(x1)
        return p.R_eff * p.N_c * (p.mu_f * self.contact_force_d2(x1) - self.visc * (d2 / zb**2 - 2 * d1**2 / zb**3))

    def squeeze_damping(self, x1):
        """Squeeze-film damping c_sq(x1) [N s/m] (times k_g, before sq_factor)."""
        return self.sq_coef / self.film_thickness(x1) ** 3

    def squeeze_damping_d1(self, x1):
        zb = self.film_thickness(x1)
        return -3.0 * self.sq_coef * self.film_thickness_d1(x1) / zb**4

    # ---- hydraulics ----
    def flow(self, x1, x2):
        """Piston velocity and chamber pressure with partial derivatives.

        Returns a dict of arrays: v [m/s], P_p [Pa], dv_dx1, dv_dx2, dP_dx1,
        dP_dx2 (SI).  Same algebra as `_physics.piston_flow`.
        """
        p = self.p
        x1, x2 = np.broadcast_arrays(np.asarray(x1, float), np.asarray(x2, float))
        F0 = p.F_s + p.k_rs * x1 + self.contact_force(x1)
        dF0 = p.k_rs + self.contact_force_d1(x1)
        c = p.c_p + p.sq_factor * self.squeeze_damping(x1)
        dc = p.sq_factor * self.squeeze_damping_d1(x1)
        ax = np.abs(x2)
        k = self.C_Q / p.A_p
        alpha2 = k * k * ax**3
        dalpha2 = 3 * k * k * x2 * ax
        B = alpha2 * c / p.A_p
        dB1 = alpha2 * dc / p.A_p
        dB2 = dalpha2 * c / p.A_p
        supply = x2 >= 0
        D = np.where(supply, p.P_s - F0 / p.A_p, F0 / p.A_p - p.P_t)
        dD1 = np.where(supply, -dF0 / p.A_p, dF0 / p.A_p)
        active = (D > 0) & (alpha2 > 0)
        Dp = np.where(active, D, 0.0)
        s = np.sqrt(B * B + 4 * alpha2 * Dp)
        with np.errstate(invalid="ignore", divide="ignore"):
            mag = np.where(active, 2 * alpha2 * Dp / np.where(active, B + s, 1.0), 0.0)
            v = np.where(supply, mag, -mag)
            den = np.where(supply, 2 * v + B, 2 * v - B)
            den = np.where(active, den, 1.0)
            sgn = np.where(supply, -1.0, 1.0)
            dv1 = np.where(active, (alpha2 * dD1 + sgn * v * dB1) / den, 0.0)
            dv2 = np.where(active, (Dp * dalpha2 + sgn * v * dB2) / den, 0.0)
        # draining against a stiff film F0 + c v cancels: use v = -alpha sqrt(P_p - P_t)
        stiff_drain = (~supply) & (-c * v > 0.5 * F0)
        with np.errstate(invalid="ignore", divide="ignore"):
            P_p = np.where(stiff_drain, p.P_t + v * v / np.where(stiff_drain, alpha2, 1.0),
                           (F0 + c * v) / p.A_p)
        with np.errstate(invalid="ignore", divide="ignore"):
            a2 = np.where(stiff_drain, alpha2, 1.0)
            dP1 = np.where(stiff_drain, 2 * v * dv1 / a2, (dF0 + dc * v + c * dv1) / p.A_p)
            dP2 = np.where(stiff_drain, 2 * v * dv2 / a2 - v * v * dalpha2 / a2**2, c * dv2 / p.A_p)
        return {"v": v, "P_p": P_p, "dv_dx1": dv1, "dv_dx2": dv2, "dP_dx1": dP1, "dP_dx2": dP2}

    def chamber_pressure(self, x1, x2):
        return self.flow(x1, x2)["P_p"]

    # ---- state space ----
    def drift(self, x1, x2):
        """f(x) [m/s, m/s]: the right-hand side with u = 0.  Returns (f1, f2)."""
        p = self.p
        fl = self.flow(x1, x2)
        f2 = -(p.k_s * (np.asarray(x2, float) + p.x_s0) + p.A_s * fl["P_p"] + p.K_mag * p.I_0) / p.c_s
        return fl["v"], f2

    def jacobian(self, x1, x2):
        """df/dx as a (..., 2, 2) array [[df1/dx1, df1/dx2], [df2/dx1, df2/dx2]]."""
        p = self.p
        fl = self.flow(x1, x2)
        J = np.empty(np.shape(fl["v"]) + (2, 2))
        J[..., 0, 0] = fl["dv_dx1"]
        J[..., 0, 1] = fl["dv_dx2"]
        J[..., 1, 0] = -p.A_s * fl["dP_dx1"] / p.c_s
        J[..., 1, 1] = -(p.k_s + p.A_s * fl["dP_dx2"]) / p.c_s
        return J

    def lg_lf_h(self, x1, x2):
        """L_g L_f h(x) = h'(x1) df1/dx2 g  [N m per mA s^2] (input gain of y'')."""
        return self.torque_d1(x1) * self.flow(x1, x2)["dv_dx2"] * self.g

    def lf_h(self, x1, x2):
        """L_f h(x) = h'(x1) f1(x) [N m/s]: the model's torque rate."""
        return self.torque_d1(x1) * self.flow(x1, x2)["v"]

    def torque_inverse(self, y, *, iterations: int = 200):
        """h^-1(y) [m] by bisection on [0, x_pz0 + 10 sigma N_c] (h is monotone there).

        Values outside [h(0), h(x_max)] are clamped to the bracket ends.
        """
        p = self.p
        y = np.asarray(y, dtype=float)
        lo = np.zeros_like(y)
        hi = np.full_like(y, p.x_pz0 + 10 * p.sigma * p.N_c)
        for _ in range(iterations):
            mid = 0.5 * (lo + hi)
            below = self.torque(mid) < y
            lo = np.where(below, mid, lo)
            hi = np.where(below, hi, mid)
            if np.all(hi - lo <= 1e-15):
                break
        return 0.5 * (lo + hi)
