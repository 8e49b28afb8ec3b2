"""Nominal model (SPEC §2): the check values, compiled kernels vs the NumPy
oracle, and analytic derivatives vs central differences."""
import math

import numpy as np
import pytest

from clutch_model.params import NOMINAL

from clutch_model import _physics
from clutch_model.model import ClutchModel

MODEL = ClutchModel(NOMINAL)


@pytest.mark.parametrize("name, x1, expected", [
    ("torque", 0.0, 1.2021),
    ("torque", 1.456e-3, 13.679),
    ("torque", 1.6e-3, 438.66),
    ("contact_force", 1.55e-3, 881.38),
    ("film_thickness", 1.5e-3, 12.541e-6),
    ("squeeze_damping", 1.5e-3, 2.823e4),
])
def test_spec_check_values(name, x1, expected):
    for value in (getattr(MODEL, name)(x1), _physics.eval1(NOMINAL, name, x1)):
        assert float(value) == pytest.approx(expected, rel=5e-4, abs=0)
        # 4 significant digits: rounding to 4 digits gives the spec's number
        assert float(f"{float(value):.4g}") == pytest.approx(float(f"{expected:.4g}"), rel=1e-12)


def test_fill_plateau_and_derived_constants():
    assert NOMINAL.F_s / NOMINAL.A_p / 1e5 == pytest.approx(1.1911, abs=5e-5)
    assert NOMINAL.C_Q == pytest.approx(6.5315e-3, rel=1e-4)
    assert NOMINAL.g == pytest.approx(6.2838e-4, rel=1e-4)
    assert NOMINAL.x_contact == pytest.approx(1.456e-3, rel=1e-12)


def test_drift_check_value():
    f1, f2 = MODEL.drift(1.2e-3, 2e-4)
    assert float(f1) == pytest.approx(4.6182e-3, rel=1e-4)
    assert float(f2) == pytest.approx(-0.10900, rel=1e-4)


X1 = np.concatenate([np.linspace(0.0, 1.7e-3, 41), [1.456e-3, 1.5e-3, 1.6e-3, 1.65e-3, 1.75e-3]])


@pytest.mark.parametrize("name", sorted(_physics.FUNCS1))
def test_compiled_matches_oracle(name):
    compiled = _physics.eval1(NOMINAL, name, X1)
    oracle = getattr(MODEL, name)(X1)
    np.testing.assert_allclose(compiled, oracle, rtol=1e-9, atol=1e-300)


def test_compiled_flow_matches_oracle_all_branches():
    x1, x2 = np.meshgrid(np.linspace(0, 1.7e-3, 23), np.linspace(-5e-4, 5e-4, 21))
    compiled = _physics.flow(NOMINAL, x1, x2)
    oracle = MODEL.flow(x1, x2)
    for key in oracle:
        np.testing.assert_allclose(compiled[key], oracle[key], rtol=1e-9, atol=1e-12, err_msg=key)


def test_flow_solves_the_force_balance():
    """The returned (v, P_p) satisfy A_p v = Q(x2, P_p) and A_p P_p = F0 + c v."""
    p = NOMINAL
    for x1 in (0.0, 1.0e-3, 1.5e-3):
        for x2 in (-3e-4, -2e-5, 2e-5, 3e-4):
            fl = MODEL.flow(x1, x2)
            v, P = float(fl["v"]), float(fl["P_p"])
            F0 = p.F_s + float(MODEL.contact_force(x1))
            c = float(MODEL.squeeze_damping(x1))
            assert p.A_p * P == pytest.approx(F0 + c * v, rel=1e-12)
            if x2 > 0:
                q = p.C_Q * math.sqrt(max(p.P_s - P, 0)) * x2**1.5
            else:
                q = -p.C_Q * math.sqrt(max(P - p.P_t, 0)) * abs(x2) ** 1.5
            assert p.A_p * v == pytest.approx(q, rel=1e-9, abs=1e-18)


def central(fun, x, h):
    return (fun(x + h) - fun(x - h)) / (2 * h)


@pytest.mark.parametrize("base, deriv", [
    ("contact_force", "contact_force_d1"), ("contact_force_d1", "contact_force_d2"),
    ("film_thickness", "film_thickness_d1"), ("film_thickness_d1", "film_thickness_d2"),
    ("torque", "torque_d1"), ("torque_d1", "torque_d2"),
    ("squeeze_damping", "squeeze_damping_d1"),
])
def test_derivatives_match_central_differences(base, deriv):
    x = np.linspace(0.2e-3, 1.62e-3, 30)
    numeric = central(getattr(MODEL, base), x, 1e-9)
    analytic = getattr(MODEL, deriv)(x)
    np.testing.assert_allclose(analytic, numeric, rtol=2e-5, atol=1e-6 * np.max(np.abs(analytic)))


def test_flow_partials_match_central_differences():
    x1 = np.array([0.3e-3, 1.0e-3, 1.45e-3, 1.5e-3, 1.55e-3])
    for x2 in (-2e-4, 5e-5, 2e-4):
        fl = MODEL.flow(x1, x2)
        for key, dkey in (("v", "dv_dx1"), ("P_p", "dP_dx1")):
            num = central(lambda a: MODEL.flow(a, x2)[key], x1, 1e-10)
            np.testing.assert_allclose(fl[dkey], num, rtol=1e-5, atol=1e-9 * np.max(np.abs(num)) + 1e-12)
        for key, dkey in (("v", "dv_dx2"), ("P_p", "dP_dx2")):
            num = central(lambda b: MODEL.flow(x1, b)[key], np.full_like(x1, x2), 1e-10)
            np.testing.assert_allclose(fl[dkey], num, rtol=1e-5, atol=1e-9 * np.max(np.abs(num)) + 1e-12)


def test_jacobian_and_lie_derivative_match_central_differences():
    x1, x2 = 1.2e-3, 1.5e-4
    J = MODEL.jacobian(x1, x2)
    for j, step in enumerate(((1e-10, 0), (0, 1e-10))):
        fp = np.array(MODEL.drift(x1 + step[0], x2 + step[1]), dtype=float)
        fm = np.array(MODEL.drift(x1 - step[0], x2 - step[1]), dtype=float)
        np.testing.assert_allclose(J[:, j], (fp - fm) / (2e-10), rtol=1e-5)
    # L_g L_f h = d(dy/dt)/du: the torque rate's sensitivity to the current via x2
    lgf = float(MODEL.lg_lf_h(x1, x2))
    num = (float(MODEL.lf_h(x1, x2 + 1e-10)) - float(MODEL.lf_h(x1, x2 - 1e-10))) / 2e-10 * NOMINAL.g
    assert lgf == pytest.approx(num, rel=1e-5)


def test_contact_force_is_stable_for_large_separation():
    """The erfc bracket cancels catastrophically far from the pack; F_c must
    stay non-negative, finite and monotone there."""
    x = np.linspace(-2e-3, 1.3e-3, 500)
    for F in (MODEL.contact_force(x), _physics.eval1(NOMINAL, "contact_force", x)):
        assert np.all(np.isfinite(F)) and np.all(F >= 0)
        assert np.all(np.diff(F) >= 0)


def test_torque_inverse_roundtrip_and_monotone():
    x = np.linspace(0, 1.6e-3 + 5e-5, 200)
    y = MODEL.torque(x)
    assert np.all(np.diff(y) > 0)
    np.testing.assert_allclose(MODEL.torque_inverse(y), x, atol=1e-12)


def _stiff_drain(x1, x2, flow):
    """Where the stiff-drain guard of the flow solution acts: x2 < 0 and -c v > F0 / 2."""
    F0 = NOMINAL.F_s + _physics.eval1(NOMINAL, "contact_force", x1)
    c = _physics.eval1(NOMINAL, "squeeze_damping", x1)
    return (x2 < 0) & (-c * flow["v"] > 0.5 * F0)


def test_observer_values_equal_the_flow_solution_and_torque_everywhere():
    # one physics kernel: flow_torque (the observer's fused form) against
    # piston_flow + torque, over the whole state range, the stiff drain included
    x1, x2 = np.meshgrid(np.linspace(0.0, 1.7e-3, 341), np.linspace(-0.5e-3, 0.5e-3, 201))
    full = _physics.flow(NOMINAL, x1, x2)
    fused = _physics.flow_and_torque(NOMINAL, x1, x2)
    stiff = _stiff_drain(x1, x2, full)
    assert stiff.sum() > 100  # the grid does reach the regime the guard is for
    np.testing.assert_allclose(fused["v"], full["v"], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(fused["P_p"], full["P_p"], rtol=1e-12, atol=1e-6)
    np.testing.assert_allclose(fused["tau"], _physics.eval1(NOMINAL, "torque", x1), rtol=1e-12)
    # and in that regime both agree with the NumPy oracle's pressure
    oracle = ClutchModel(NOMINAL).flow(x1[stiff], x2[stiff])
    np.testing.assert_allclose(fused["P_p"][stiff], oracle["P_p"], rtol=1e-9)
