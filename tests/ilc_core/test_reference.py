"""Reference trajectory (SPEC §4)."""
import numpy as np
import pytest

from clutch_model.params import NOMINAL
from ilc_core.errors import ConfigError
from clutch_model.model import ClutchModel
from ilc_core.reference import ReferenceSettings, build_reference

MODEL = ClutchModel(NOMINAL)
REF = build_reference(MODEL, 400, 1e-3)


def test_grid_and_contact_tick():
    assert REF.t.shape == (400,)
    assert REF.t[185] == pytest.approx(0.185)
    assert REF.contact_index == 185
    # tick 185 is in the position-led branch: exactly at x_c with zero velocity
    assert REF.piston_position[185] == pytest.approx(1.456e-3, rel=1e-12)
    assert REF.piston_velocity[185] == pytest.approx(0.0, abs=1e-15)
    # the second derivative at tick 185 is the left value 6 x_c (1 - 2) / t_c^2
    assert REF.piston_accel[185] == pytest.approx(-6 * 1.456e-3 / 0.185**2, rel=1e-12)


def test_branches_are_consistent_through_the_model():
    np.testing.assert_allclose(REF.torque, MODEL.torque(REF.piston_position), rtol=1e-9)
    assert REF.torque[0] == pytest.approx(1.2021, rel=1e-4)
    s = REF.t[186:] - 0.185
    expected = MODEL.torque(1.456e-3) + 1000.0 * (s - 0.02 * (1 - np.exp(-s / 0.02)))
    np.testing.assert_allclose(REF.torque[186:], expected, rtol=1e-12)
    assert np.all(np.diff(REF.piston_position) >= -1e-18)


@pytest.mark.parametrize("sl", [slice(1, 185), slice(187, 399)])
def test_derivatives_match_finite_differences_on_each_side(sl):
    """Analytic first/second derivatives vs finite differences of a fine grid."""
    fine = build_reference(MODEL, 40000, 1e-5)
    idx = np.arange(400)[sl] * 100
    for sig, d1, d2 in ((fine.piston_position, REF.piston_velocity, REF.piston_accel),
                        (fine.torque, REF.torque_rate, REF.torque_accel)):
        num1 = (sig[idx + 1] - sig[idx - 1]) / 2e-5
        num2 = (sig[idx + 1] - 2 * sig[idx] + sig[idx - 1]) / 1e-10
        np.testing.assert_allclose(d1[sl], num1, rtol=1e-4, atol=1e-6 * np.abs(d1).max())
        np.testing.assert_allclose(d2[sl], num2, rtol=2e-3, atol=1e-4 * np.abs(d2).max())


def test_contact_time_outside_trial_is_refused():
    with pytest.raises(ConfigError, match="t_c"):
        build_reference(MODEL, 100, 1e-3, ReferenceSettings(t_c=0.2))
