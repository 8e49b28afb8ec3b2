"""Observer (SPEC §5, docs/algorithms.md §1): compiled vs oracle, gain design,
fixed-step stability, convergence from a wrong initial estimate, accuracy on
the benchmark plant."""
import sys

import numpy as np
import pytest

from clutch_ilc.config.loader import load_config
from clutch_model.params import NOMINAL
from ilc_core.errors import ConfigError, NonFiniteError, ShapeError
from clutch_model.model import ClutchModel
from clutch_model.nominal_sim import NominalPlant
from ilc_core.observer.observer import (Observer, ObserverSettings, design_observer_gains, observer_stability,
                               x1_limit)
from ilc_core.reference import build_reference
from ilc_core.trajectory import desired_trajectory

TS = 1e-3
MODEL = ClutchModel(NOMINAL)
REF = build_reference(MODEL, 400, TS)
DESIRED = desired_trajectory(MODEL, REF)
GAINS = design_observer_gains(NOMINAL, REF, TS, 1.0)
X0_WRONG = (0.3e-3, 0.0)  # piston estimate 0.3 mm off at t = 0


@pytest.fixture(scope="module")
def nominal_noisy_trial():
    return NominalPlant(NOMINAL, TS, sigma_w=1.0, seed=3).run_trial(DESIRED.u)


@pytest.fixture(scope="module")
def bench():
    """Benchmark plant trials under the reference's desired input and the default fill."""
    from clutch_ilc.config.factory import make_plant
    from clutch_ilc.learning.profiles import fill_profile

    cfg = load_config()
    clean = make_plant(cfg.with_values("noise", sigma_w=0.0))
    noisy = make_plant(cfg)
    out = {}
    for name, u in (("fill", fill_profile(REF.t)), ("desired", DESIRED.u)):
        out[name] = (u, clean.run_trial(u), noisy.run_trial(u))
    return out


def test_f64_matches_oracle_tick_for_tick(nominal_noisy_trial):
    rec = nominal_noisy_trial
    fast = Observer(NOMINAL, GAINS, TS, kernel="f64", x_hat0=X0_WRONG).run(rec.current, rec.torque_meas)
    slow = Observer(NOMINAL, GAINS, TS, kernel="oracle", x_hat0=X0_WRONG).run(rec.current, rec.torque_meas)
    assert fast.shape == (400, 2) and fast.dtype == np.float64
    np.testing.assert_allclose(fast, slow, rtol=1e-10, atol=1e-15)


def test_run_rows_are_the_estimate_before_each_measurement(nominal_noisy_trial):
    rec = nominal_noisy_trial
    obs = Observer(NOMINAL, GAINS, TS, x_hat0=X0_WRONG)
    rows = obs.run(rec.current[:50], rec.torque_meas[:50])
    assert np.array_equal(rows[0], X0_WRONG)
    obs.reset()
    stepped = [obs.state]
    for k in range(49):
        stepped.append(obs.step(rec.current[k], rec.torque_meas[k]))
    np.testing.assert_array_equal(rows, np.array(stepped))
    # run() starts each trial from the initial estimate again
    np.testing.assert_array_equal(obs.run(rec.current[:50], rec.torque_meas[:50]), rows)


def test_gain_table_lookup_matches_between_kernels():
    from ilc_core.observer import _observer

    k = _observer.ObserverKernel(NOMINAL, GAINS.table, GAINS.x1_max, GAINS.x2_max, TS, 4)
    for x1 in np.linspace(-1e-4, GAINS.x1_max + 1e-4, 97):
        assert k.gain(x1) == pytest.approx(GAINS.gain(x1), rel=1e-12, abs=0)
    assert GAINS.gain(GAINS.x1_grid[7]) == pytest.approx(tuple(GAINS.table[7]), rel=1e-12)


def test_design_is_stable_at_every_grid_point():
    radius = GAINS.design["spectral_radius"]
    assert radius.shape == (GAINS.points,)
    assert np.all(radius < 1.0)
    assert GAINS.x1_max == pytest.approx(x1_limit(NOMINAL))


def test_substeps_are_needed_after_contact():
    """One 1 ms Euler step is unstable at x1 = 1.6 mm (spool stiffness ~3.4e3 1/s);
    the default 4 sub-steps are stable on the whole box up to 1.61 mm (docs §1.4)."""
    x1, x2 = np.meshgrid(np.linspace(0.0, 1.61e-3, 70), np.linspace(-0.5e-3, 0.5e-3, 21), indexing="ij")
    assert observer_stability(NOMINAL, GAINS, TS, x1, x2).max() < 1.0
    one = design_observer_gains(NOMINAL, REF, TS, 1.0, ObserverSettings(substeps=1))
    x2_line = np.linspace(-0.5e-3, 0.5e-3, 41)
    assert observer_stability(NOMINAL, one, TS, np.full(41, 1.6e-3), x2_line).max() > 1.0


def test_converges_from_wrong_estimate_on_the_nominal_model():
    rec = NominalPlant(NOMINAL, TS).run_trial(DESIRED.u)
    x_hat = Observer(NOMINAL, GAINS, TS, x_hat0=X0_WRONG).run(rec.current, rec.torque_meas)
    err = np.abs(x_hat[:, 0] - rec.piston_pos)
    assert err[0] == pytest.approx(0.3e-3)
    assert err[150] < 0.1e-3                  # pulled in during the fill
    assert err[REF.contact_index:].max() < 5e-6  # from contact on: micrometres
    assert err[-50:].max() < 1e-6


def _contact_tick(rec, level=20.0):
    return int(np.argmax(np.asarray(rec.torque_true) > level))


def test_converges_from_wrong_estimate_on_the_benchmark_plant(bench):
    """Noise-free plant: after the plant's contact the estimate sits on the
    model-equivalent position h_nom^-1(h_plant(x_p)) to within 3 um, whatever the start."""
    for name, (u, clean, _) in bench.items():
        kc = _contact_tick(clean)
        equivalent = MODEL.torque_inverse(clean.torque_true)
        for x0 in ((0.0, 0.0), X0_WRONG):
            x_hat = Observer(NOMINAL, GAINS, TS, x_hat0=x0).run(u, clean.torque_meas)
            assert np.all(np.isfinite(x_hat))
            assert np.abs(x_hat[kc + 20:, 0] - equivalent[kc + 20:]).max() < 3e-6, name


def test_piston_error_bound_after_contact_on_the_noisy_plant(bench):
    """|x_hat1 - x_p| <= 20 um from 20 ms after the plant's contact to the end.

    Justification: the plant's torque map is the nominal one shifted by the
    contact-point mismatch, x_pz0 x 1.01 = +16 um (plus sigma x 1.05, mu_f x 0.95,
    k_rs), so the torque the observer fits corresponds to a nominal position
    15-16 um short of the true one; noise (1 N m ~ 0.2 um there) and the
    filter lag add < 3 um (test above)."""
    for name, (u, _, noisy) in bench.items():
        kc = _contact_tick(noisy)
        x_hat = Observer(NOMINAL, GAINS, TS, x_hat0=X0_WRONG).run(u, noisy.torque_meas)
        err = np.abs(x_hat[kc + 20:, 0] - np.asarray(noisy.piston_pos)[kc + 20:])
        assert err.max() < 20e-6, name
        assert err.max() > 10e-6, name  # the static offset is real: the bound is not loose


def test_stable_along_the_whole_noisy_trial(bench):
    """Spectral radius of the linearised per-tick map < 1 at every tick of the
    observer's own trajectory, before and after contact."""
    u, _, noisy = bench["fill"]
    x_hat = Observer(NOMINAL, GAINS, TS).run(u, noisy.torque_meas)
    radius = observer_stability(NOMINAL, GAINS, TS, x_hat[:, 0], x_hat[:, 1])
    assert radius.max() < 1.0
    assert np.abs(x_hat[:, 1]).max() <= 0.5e-3 and x_hat[:, 0].min() >= 0.0


def test_clamps_keep_the_estimate_in_the_box():
    obs = Observer(NOMINAL, GAINS, TS, x_hat0=(1.0e-3, 0.0))
    x = obs.step(1200.0, 1e6)  # absurd torque: innovation drives the estimate to the stops
    assert 0.0 <= x[0] <= GAINS.x1_max and abs(x[1]) <= GAINS.x2_max
    x = obs.step(0.0, -1e6)
    assert 0.0 <= x[0] <= GAINS.x1_max and abs(x[1]) <= GAINS.x2_max


def test_refuses_bad_arguments():
    obs = Observer(NOMINAL, GAINS, TS)
    with pytest.raises(ShapeError):
        obs.run(np.zeros(10), np.zeros(9))
    with pytest.raises(NonFiniteError):
        obs.run(np.zeros(10), np.full(10, np.nan))
    with pytest.raises(ShapeError):
        obs.reset((0.0, 0.0, 0.0))
    with pytest.raises(ConfigError):
        Observer(NOMINAL, GAINS, TS, kernel="f32")
    with pytest.raises(ConfigError):
        design_observer_gains(NOMINAL, REF, TS, 1.0, ObserverSettings(table_points=1))


def test_controller_modules_stay_pure():
    """ilc_core's observer and learning modules load no bus, no clock, no threads of their own."""
    import pathlib
    import re
    import subprocess

    code = ("import sys, ilc_core.observer.observer, ilc_core.laws.ilc, ilc_core.laws.gain_design, clutch_model.nominal_sim; "
            "print(' '.join(m for m in ('can', 'cantools') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == ""
    root = pathlib.Path(__file__).resolve().parents[2]
    for name in ("ilc_core/observer/observer.py", "ilc_core/laws/ilc.py", "ilc_core/laws/gain_design.py",
                 "clutch_model/nominal_sim.py", "ilc_core/trajectory.py", "ilc_core/observer/_observer.pyx",
                 "ilc_core/laws/_ilc.pyx", "clutch_model/_nominal.pyx"):
        text = (root / name).read_text()
        assert not re.search(r"^\s*(import|from)\s+(can|cantools|time|threading)\b", text, re.M), name
        assert not re.search(r"^\s*print\(", text, re.M), name


def test_f64_matches_oracle_anywhere_in_the_box():
    """Random starts over the whole clamp box (exhaust side, deep contact, the stops)
    and random inputs: the compiled tick equals the oracle's."""
    rng = np.random.default_rng(11)
    fast = Observer(NOMINAL, GAINS, TS, kernel="f64")
    slow = Observer(NOMINAL, GAINS, TS, kernel="oracle")
    for _ in range(40):
        x0 = (rng.uniform(0.0, GAINS.x1_max), rng.uniform(-GAINS.x2_max, GAINS.x2_max))
        u = rng.uniform(0.0, 1200.0, 8)
        y = rng.uniform(0.0, 600.0, 8)
        np.testing.assert_allclose(fast.run(u, y, x0), slow.run(u, y, x0), rtol=1e-9, atol=1e-14)
        np.testing.assert_allclose(fast.state, slow.state, rtol=1e-9, atol=1e-14)
