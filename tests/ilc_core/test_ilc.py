"""Learning laws (SPEC §6, docs/algorithms.md §2-3): Q-filter vs scipy,
derivatives, compiled update vs oracle, limits, and learning on the nominal
model used as its own plant."""
import sys
import types

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from clutch_model.params import NOMINAL
from ilc_core.errors import ConfigError, ShapeError
from ilc_core.laws.gain_design import design_learning_gains, jacobian_bounds
from ilc_core.laws.ilc import (ConventionalLaw, ConventionalSettings, PleadLaw, PleadSettings, ProposedGains,
                          ProposedLaw, QFilterSettings, conventional_gain_oracle, derivatives, plead_update,
                          qfilter, qfilter_oracle)
from clutch_model.model import ClutchModel
from clutch_model.nominal_sim import NominalPlant
from ilc_core.observer.observer import Observer, design_observer_gains
from ilc_core.reference import build_reference
from ilc_core.trajectory import desired_trajectory

TS = 1e-3
MODEL = ClutchModel(NOMINAL)
REF = build_reference(MODEL, 400, TS)
DESIRED = desired_trajectory(MODEL, REF)
LITERAL = design_learning_gains(jacobian_bounds(MODEL, DESIRED.x, TS))
#: gains of the learning tests (stated in docs/algorithms.md and the report)
PROPOSED_TEST = ProposedGains(G0y=0.3, G1y=0.01, G2x=LITERAL.G2x)
CONVENTIONAL_TEST = ConventionalSettings(s0=0.3, s1=0.01, s2_cap=1e-4)


@pytest.fixture(scope="module")
def trial():
    """A noisy trial of the nominal model and its observer estimate."""
    rec = NominalPlant(NOMINAL, TS, sigma_w=1.0, seed=5).run_trial(DESIRED.u - 3.0)
    gains = design_observer_gains(NOMINAL, REF, TS, 1.0)
    x_hat = Observer(NOMINAL, gains, TS).run(rec.current, rec.torque_meas)
    return rec.current, rec.torque_meas, x_hat


@settings(max_examples=30, deadline=None)
@given(n=st.integers(28, 600), cutoff=st.floats(1.0, 450.0), seed=st.integers(0, 2**31))
def test_qfilter_matches_scipy_filtfilt(n, cutoff, seed):
    x = np.random.default_rng(seed).standard_normal(n).cumsum()
    b, a = signal.butter(2, cutoff / 500.0)
    expected = signal.filtfilt(b, a, x)
    got = qfilter(x, cutoff, TS)
    np.testing.assert_allclose(got, expected, rtol=1e-10, atol=1e-10 * np.abs(x).max())


def test_qfilter_passes_a_ramp_and_kills_nyquist():
    t = np.arange(400) * TS
    ramp = 3.0 + 1000.0 * t
    err = np.abs(qfilter(ramp, 50.0, TS) - ramp)
    assert err[40:-40].max() < 1e-4   # a 1000 N m/s ramp passes inside the trial
    assert err[0] > 0.1               # the end transient of filtfilt's padding is real (0.2 N m)
    alt = np.cos(np.pi * np.arange(400))
    assert np.abs(qfilter(alt, 50.0, TS)[20:-20]).max() < 1e-2   # Nyquist: < -40 dB


def test_derivatives_stencils():
    t = np.arange(50) * TS
    s = 2.0 * t**2 + t
    d = derivatives(s, TS)
    np.testing.assert_allclose(d[1], np.gradient(s, TS), rtol=1e-12)
    np.testing.assert_allclose(d[1, 1:-1], 4.0 * t[1:-1] + 1.0, rtol=1e-9)
    np.testing.assert_allclose(d[2], 4.0, rtol=1e-6)   # exact for a parabola, ends copied
    np.testing.assert_array_equal(d, derivatives(s, TS, kernel="oracle"))


def test_proposed_f64_matches_oracle(trial):
    u, y, x_hat = trial
    per_tick = ProposedGains(G0y=np.linspace(0.0, 0.5, 400), G1y=0.01, G2y=1e-6, G0x=50.0, G1x=2.0,
                             G2x=LITERAL.G2x)
    for gains in (LITERAL, PROPOSED_TEST, per_tick):
        fast = ProposedLaw(NOMINAL, REF, TS, gains, kernel="f64").update_arrays(u, y, x_hat)
        slow = ProposedLaw(NOMINAL, REF, TS, gains, kernel="oracle").update_arrays(u, y, x_hat)
        np.testing.assert_allclose(fast, slow, rtol=1e-10, atol=1e-9)
        assert not np.allclose(fast, u)  # the update does something


def test_conventional_f64_matches_oracle(trial):
    u, y, x_hat = trial
    for s in (ConventionalSettings(), CONVENTIONAL_TEST, ConventionalSettings(s0=1.0, s1=0.1, s2_cap=0.05)):
        fast = ConventionalLaw(NOMINAL, REF, TS, s, kernel="f64").update_arrays(u, y, x_hat)
        slow = ConventionalLaw(NOMINAL, REF, TS, s, kernel="oracle").update_arrays(u, y, x_hat)
        np.testing.assert_allclose(fast, slow, rtol=1e-10, atol=1e-9)


def test_conventional_gain_is_the_capped_model_inverse(trial):
    x_hat = trial[2]
    cap = 1e-4
    s2 = conventional_gain_oracle(MODEL, x_hat, cap)
    lglfh = MODEL.lg_lf_h(x_hat[:, 0], x_hat[:, 1])
    assert np.all((s2 > 0) & (s2 <= cap))
    inverse = lglfh * cap > 1.0
    assert 50 < inverse.sum() < 400  # both branches occur on a real trial
    np.testing.assert_allclose(s2[inverse] * lglfh[inverse], 1.0, rtol=1e-12)


def test_input_limits(trial):
    u, y, x_hat = trial
    huge = ProposedGains(G0y=1e4)
    for law in (ProposedLaw(NOMINAL, REF, TS, huge), ProposedLaw(NOMINAL, REF, TS, huge, kernel="oracle"),
                ConventionalLaw(NOMINAL, REF, TS, ConventionalSettings(s0=1e4))):
        out = law.update_arrays(u, y, x_hat)
        assert out.min() == 0.0 and out.max() == 1200.0


def test_plead_lead_and_tail_padding():
    rng = np.random.default_rng(0)
    u = 200.0 + rng.standard_normal(400)
    y = REF.torque + rng.standard_normal(400)
    s = PleadSettings(L=0.7, lead_ticks=5, cutoff_hz=40.0)
    e = qfilter_oracle(REF.torque - y, 40.0, TS)
    e_lead = np.concatenate([e[5:], np.full(5, e[-1])])
    expected = np.clip(qfilter_oracle(u + 0.7 * e_lead, 40.0, TS), 0.0, 1200.0)
    np.testing.assert_allclose(plead_update(u, y, REF.torque, s, TS), expected, rtol=1e-13)
    law = PleadLaw(REF, TS, s)
    np.testing.assert_allclose(law.update_arrays(u, y), expected, rtol=1e-13)
    no_lead = plead_update(u, y, REF.torque, PleadSettings(L=0.7, lead_ticks=0, cutoff_hz=40.0), TS)
    assert np.abs(no_lead - expected).max() > 1e-3


def _learn(law, u0, trials=20):
    """Max |y_d - h(x)| per trial on the noise-free nominal model as its own plant."""
    plant = NominalPlant(NOMINAL, TS)
    observer = Observer(NOMINAL, design_observer_gains(NOMINAL, REF, TS, 1.0), TS)
    u, errors = np.array(u0, float), []
    for _ in range(trials):
        rec = plant.run_trial(u)
        errors.append(np.abs(REF.torque - rec.torque_true).max())
        u = law.update_arrays(u, rec.torque_meas, observer.run(u, rec.torque_meas))
    return np.array(errors)


def test_proposed_law_learns_on_the_nominal_model():
    """G0y = 0.3 mA/(N m), G1y = 0.01 mA/(N m/s), G2x = §3.1 (33.6 mA/(m/s^2)),
    from u_d - 3 mA (46 N m max error): below 1 N m within 20 trials."""
    err = _learn(ProposedLaw(NOMINAL, REF, TS, PROPOSED_TEST), DESIRED.u - 3.0)
    assert err[0] > 40.0
    assert err[-1] < 1.0
    assert err[-5:].max() < 0.1 * err[0]


def test_conventional_law_learns_on_the_nominal_model():
    """s0 = 0.3 mA/(N m), s1 = 0.01 mA/(N m/s), s2 = 1/LgLfh capped at 1e-4 mA/(N m/s^2)."""
    err = _learn(ConventionalLaw(NOMINAL, REF, TS, CONVENTIONAL_TEST), DESIRED.u - 3.0)
    assert err[0] > 40.0
    assert err[-1] < 5.0
    assert err[-5:].max() < 0.2 * err[0]


def test_literal_gains_do_not_learn_the_torque_in_20_trials():
    """Documented finding (docs/algorithms.md §4): with the §3.1 gains alone
    (G0y 6e-5, G1y 2e-7) only the G2x state term acts; it learns the fill
    but not the ramp, and the torque error grows over 20 trials."""
    err = _learn(ProposedLaw(NOMINAL, REF, TS, LITERAL), DESIRED.u - 3.0)
    assert err[-1] > err[0]


def test_update_takes_a_stored_trial(trial):
    u, y, x_hat = trial
    law = ProposedLaw(NOMINAL, REF, TS, PROPOSED_TEST)
    stored = types.SimpleNamespace(current=u, torque_meas=y, x_hat=x_hat)
    np.testing.assert_array_equal(law.update(stored), law.update_arrays(u, y, x_hat))
    assert law.describe()["gains"]["G0y"] == 0.3


def test_refuses_bad_arguments(trial):
    u, y, x_hat = trial
    law = ProposedLaw(NOMINAL, REF, TS, PROPOSED_TEST)
    with pytest.raises(ShapeError):
        law.update_arrays(u[:-1], y, x_hat)
    with pytest.raises(ShapeError):
        law.update_arrays(u, y, x_hat[:, :1])
    with pytest.raises(ShapeError):
        ProposedLaw(NOMINAL, REF, TS, ProposedGains(G0y=np.ones(3)))
    with pytest.raises(ConfigError):
        ProposedLaw(NOMINAL, REF, TS, PROPOSED_TEST, QFilterSettings(cutoff_hz=600.0))
    with pytest.raises(ConfigError):
        ConventionalLaw(NOMINAL, REF, TS, ConventionalSettings(s2_cap=0.0))
    with pytest.raises(ConfigError):
        ProposedLaw(NOMINAL, REF, TS, PROPOSED_TEST, kernel="f32")


