"""The benchmark plant against SPEC §3 written out independently here (the
compiled kernel and the oracle share an author; these pin both to the text)."""
import math

import numpy as np
import pytest

from firmware_sim.plant import BenchmarkPlant
from firmware_sim.settings import PlantSettings
from clutch_model.model import ClutchModel
from clutch_model.params import NOMINAL

# SPEC §3 numbers, typed in from the text (not read from PlantSettings)
M_S, K_FF, TAU_FB, TAU_SENS, X_S_MAX = 5e-3, 0.10, 2e-3, 1 / (2 * math.pi * 200.0), 0.5e-3


def engines():
    for kernel in ("f64", "oracle"):
        plant = BenchmarkPlant(NOMINAL, PlantSettings(), Ts=1e-3, sigma_w=0.0, truncate_sigmas=3.0,
                               seed=0, kernel=kernel)
        yield kernel, plant


@pytest.mark.parametrize("x_s", [2e-4, -2e-4, 3e-6])
def test_right_hand_side_is_the_spec_formula(x_s):
    u, x_p, v_s, P_fb, tau = 250.0, 1.2e-3, 0.01, 1.5e5, 5.0
    for kernel, plant in engines():
        p = plant.params
        assert p.I_0 == 55.0 and p.K_mag == pytest.approx(1.745e-2 * 1.04)
        model = ClutchModel(p)
        fl = model.flow(x_p, x_s)
        v, P_p = float(fl["v"]), float(fl["P_p"])
        A_q = 2 * math.sqrt(2 * p.r_n) * abs(x_s) ** 1.5
        dP = max(p.P_s - P_p, 0.0) if x_s >= 0 else max(P_p - p.P_t, 0.0)
        F_flow = K_FF * A_q * dP * math.copysign(1.0, x_s)
        expected = [
            v,
            v_s,
            (p.K_mag * (u - p.I_0) - p.k_s * (x_s + p.x_s0) - p.c_s * v_s - p.A_s * P_fb - F_flow) / M_S,
            (P_p - P_fb) / TAU_FB,
            (float(model.torque(x_p)) - tau) / TAU_SENS,
        ]
        got = plant._engine.derivative(np.array([x_p, x_s, v_s, P_fb, tau]), u)
        np.testing.assert_allclose(got, expected, rtol=1e-10, err_msg=kernel)


@pytest.mark.parametrize("state, expected", [
    # exactly at the stop: an outward velocity is zeroed (inclusive), an inward one kept
    ([1e-3, X_S_MAX, 0.1, 0, 0], [1e-3, X_S_MAX, 0.0, 0, 0]),
    ([1e-3, X_S_MAX, -0.1, 0, 0], [1e-3, X_S_MAX, -0.1, 0, 0]),
    ([1e-3, -X_S_MAX, -0.1, 0, 0], [1e-3, -X_S_MAX, 0.0, 0, 0]),
    ([1e-3, -X_S_MAX, 0.1, 0, 0], [1e-3, -X_S_MAX, 0.1, 0, 0]),
    # beyond the stop: clamped
    ([1e-3, 0.6e-3, 0.2, 0, 0], [1e-3, X_S_MAX, 0.0, 0, 0]),
    # inside: untouched; the piston is clamped at 0 from below
    ([-1e-9, 1e-4, 0.3, 7.0, 8.0], [0.0, 1e-4, 0.3, 7.0, 8.0]),
])
def test_end_stops_are_inclusive(state, expected):
    for kernel, plant in engines():
        np.testing.assert_array_equal(plant._engine.end_stops(np.array(state, float)), expected,
                                      err_msg=kernel)


def test_sensor_is_a_200_hz_first_order_lag():
    """The sensor state relaxes towards h(x_p) at the rate 1/tau, tau = 1/(2 pi 200 Hz)."""
    for kernel, plant in engines():
        model = ClutchModel(plant.params)
        h = float(model.torque(0.0))
        X0 = np.array([0.0, 0.0, 0.0, 0.0, h + 10.0])  # sensor 10 N m above the true torque
        d = plant._engine.derivative(X0, 0.0)[4]
        assert d == pytest.approx(-10.0 / TAU_SENS, rel=1e-12)
