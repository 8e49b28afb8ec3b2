"""Benchmark plant (SPEC §3): compiled kernel vs NumPy oracle, physical
plausibility, noise, end stops and input validation."""
import numpy as np
import pytest

from clutch_ilc.learning.profiles import fill_profile
from firmware_sim.plant import BenchmarkPlant, TrialRecord, truncated_gaussian
from firmware_sim.settings import PlantSettings
from firmware_sim.errors import PlantConfigError as ConfigError, PlantInputError as ShapeError
from clutch_model.model import ClutchModel
from clutch_model.params import NOMINAL

TS = 1e-3
N = 400
T = np.arange(N) * TS
SIGNALS = ("torque_meas", "torque_true", "piston_pos", "chamber_pressure", "spool_pos")


def make(kernel="f64", sigma_w=1.0, seed=0, settings=PlantSettings(), truncate_sigmas=3.0):
    return BenchmarkPlant(NOMINAL, settings, Ts=TS, sigma_w=sigma_w,
                          truncate_sigmas=truncate_sigmas, seed=seed, kernel=kernel)


def contact_tick(plant, rec) -> int:
    """First tick at or past the plant's contact position x_c (SPEC §4 definition)."""
    idx = np.flatnonzero(rec.piston_pos >= plant.params.x_contact)
    assert idx.size, "piston never reached the pack"
    return int(idx[0])


@pytest.fixture(scope="module")
def fill_trials():
    """The same fill trial (fast fill, hold, ramp: reaches the pack) on both kernels."""
    u = fill_profile(T)
    compiled, oracle = make("f64", seed=5), make("oracle", seed=5)
    return compiled, compiled.run_trial(u), oracle.run_trial(u), u


# ---- compiled vs oracle ----

def test_compiled_matches_oracle_over_a_whole_trial(fill_trials):
    plant, rec_c, rec_o, _ = fill_trials
    assert contact_tick(plant, rec_c) < N - 50  # the comparison covers contact and the ramp
    assert np.abs(rec_o.spool_pos).max() > 0.4e-3  # and the spool near its stop
    for name in SIGNALS:
        c, o = getattr(rec_c, name), getattr(rec_o, name)
        scale = np.abs(o).max()
        assert scale > 0
        np.testing.assert_allclose(c, o, rtol=1e-6, atol=1e-6 * scale, err_msg=name)


def test_right_hand_sides_agree_on_every_branch():
    """Supply, exhaust, x_s = 0 (sign(0) = 0) and beyond the stop, in and out of contact."""
    c, o = make("f64")._engine, make("oracle")._engine
    for x_p in (0.0, 1.0e-3, 1.5e-3, 1.6e-3):
        for x_s in (-0.6e-3, -2e-4, 0.0, 2e-4, 0.5e-3):
            X = np.array([x_p, x_s, 0.01, 1.5e5, 20.0])
            np.testing.assert_allclose(c.derivative(X, 300.0), o.derivative(X, 300.0),
                                       rtol=1e-9, atol=1e-9)


def test_no_flow_force_at_centred_spool():
    """At x_s = 0 the flow force vanishes: dv_s/dt is the spring/magnet/feedback balance alone."""
    plant = make()
    p, s = plant.params, plant.settings
    X = np.array([1e-3, 0.0, 0.0, 1.0e5, 5.0])
    expected = (p.K_mag * (250.0 - p.I_0) - p.k_s * p.x_s0 - p.A_s * 1.0e5) / s.m_s
    assert plant._engine.derivative(X, 250.0)[2] == pytest.approx(expected, rel=1e-12)
    # a tiny opening adds a (tiny) closing flow force
    X[1] = 1e-5
    dv = plant._engine.derivative(X, 250.0)[2]
    assert dv < expected - p.k_s * 1e-5 / s.m_s


def test_step_by_step_equals_run_trial(fill_trials):
    _, rec, _, u = fill_trials
    plant = make("f64", seed=5)
    samples = [plant.step(x) for x in u]
    for name in SIGNALS:
        np.testing.assert_array_equal(np.array([getattr(s, name) for s in samples]), getattr(rec, name))
    np.testing.assert_array_equal([s.t for s in samples], rec.t)


def test_initial_state_and_first_sample():
    plant = make(sigma_w=0.0)
    h0 = float(ClutchModel(plant.params).torque(0.0))
    np.testing.assert_array_equal(plant.state, [0.0, 0.0, 0.0, 0.0, h0])
    rec = plant.run_trial(np.full(N, 300.0))
    # sampled at the start of tick 0: nothing has moved yet
    assert rec.piston_pos[0] == 0.0 and rec.spool_pos[0] == 0.0
    assert rec.torque_meas[0] == rec.torque_true[0] == pytest.approx(h0, rel=1e-12)
    assert rec.chamber_pressure[0] == pytest.approx(plant.params.F_s / plant.params.A_p, rel=1e-12)
    assert rec.spool_pos[1] > 0  # the current of tick 0 acts within tick 0
    assert np.any(plant.state != [0.0, 0.0, 0.0, 0.0, h0])
    plant.reset()
    np.testing.assert_array_equal(plant.state, [0.0, 0.0, 0.0, 0.0, h0])


def test_every_trial_starts_from_the_initial_state():
    plant = make(sigma_w=0.0)
    u = fill_profile(T)
    first, second = plant.run_trial(u), plant.run_trial(u)
    for name in SIGNALS:
        np.testing.assert_array_equal(getattr(first, name), getattr(second, name))


# ---- plausibility ----

@pytest.fixture(scope="module")
def constant_185():
    plant = make(sigma_w=0.0)
    return plant, plant.run_trial(np.full(N, 185.0))


def test_pressure_holds_the_fill_plateau_until_contact_then_rises(constant_185):
    plant, rec = constant_185
    k_c = contact_tick(plant, rec)
    plateau = plant.params.F_s / plant.params.A_p
    assert 100 < k_c < N - 20
    # the free stroke; in the last few ms before x_c the squeeze film (c v) and
    # the return-spring rate already lift the pressure past 10 % (physics, SPEC §3)
    before = rec.chamber_pressure[:k_c - 10]
    assert np.all(np.abs(before / plateau - 1.0) < 0.10)
    assert np.all(np.diff(before) > -1e-6 * plateau)  # no pressure drop while filling
    after = rec.chamber_pressure[k_c:]
    assert after[-1] > 1.15 * plateau
    assert after[-1] > before.max()


def test_torque_before_contact_is_viscous(constant_185):
    plant, rec = constant_185
    k_c = contact_tick(plant, rec)
    before = rec.torque_true[:k_c - 20]
    assert np.all((before > 1.0) & (before < 10.0))
    assert 1.0 < rec.torque_true[k_c // 2] < 3.0  # mid-stroke: a couple of N m
    # the viscous term dominates: the asperity part is under 10 %
    model = ClutchModel(plant.params)
    p = plant.params
    asperity = p.R_eff * p.N_c * p.mu_f * model.contact_force(rec.piston_pos[:k_c - 20])
    assert np.all(asperity < 0.1 * before)
    # and the torque climbs well past the viscous level after contact
    assert rec.torque_true[-1] > 3 * before.max()


def test_higher_current_fills_sooner():
    contact = {}
    for current in (185.0, 200.0, 250.0):
        plant = make(sigma_w=0.0)
        contact[current] = contact_tick(plant, plant.run_trial(np.full(N, current)))
    assert contact[250.0] < contact[200.0] < contact[185.0]


def test_fill_profile_reaches_the_pack_near_the_reference_contact(fill_trials):
    plant, rec, _, _ = fill_trials
    t_c = rec.t[contact_tick(plant, rec)]
    assert 0.165 <= t_c <= 0.205 and t_c != pytest.approx(0.185, abs=5e-4)
    assert 50.0 < rec.torque_true[-1] < 300.0


# ---- noise ----

def test_same_seed_same_trials_other_seed_differs():
    u = fill_profile(T)
    a, b, c = make(seed=11), make(seed=11), make(seed=12)
    a1, a2 = a.run_trial(u), a.run_trial(u)
    b1, b2 = b.run_trial(u), b.run_trial(u)
    np.testing.assert_array_equal(a1.torque_meas, b1.torque_meas)
    np.testing.assert_array_equal(a2.torque_meas, b2.torque_meas)
    assert not np.array_equal(a1.torque_meas, a2.torque_meas)  # successive trials differ
    assert not np.array_equal(a1.torque_meas, c.run_trial(u).torque_meas)
    np.testing.assert_array_equal(a1.torque_true, a2.torque_true)  # noise touches only y


def spec_noise(seed: int, trial: int, n: int, sigma_w: float) -> np.ndarray:
    """SPEC §3's procedure written out again: default_rng([seed, i]), one draw,
    then one redraw call per pass for the entries beyond 3, in index order."""
    rng = np.random.default_rng([seed, trial])
    w = rng.standard_normal(n)
    while True:
        idx = [k for k in range(n) if abs(w[k]) > 3.0]
        if not idx:
            return sigma_w * w
        for k, v in zip(idx, rng.standard_normal(len(idx))):
            w[k] = v


def test_trial_i_draws_its_noise_from_its_own_generator():
    plant = make(sigma_w=1.5, seed=7)
    u = np.full(N, 185.0)
    for i in (1, 2, 3):
        plant.run_trial(u)
        assert plant.trial == i
        np.testing.assert_array_equal(plant.noise[:N], spec_noise(7, i, N, 1.5))


def test_a_trial_replayed_alone_is_the_same_trial():
    u = fill_profile(T)
    run = make(seed=4)
    records = [run.run_trial(u) for _ in range(5)]
    alone = make(seed=4)
    alone.reset(N, trial=5)
    rec5 = alone.run_trial(u)
    np.testing.assert_array_equal(rec5.torque_meas, records[4].torque_meas)
    assert not np.array_equal(rec5.torque_meas, records[3].torque_meas)


def test_reset_refuses_a_trial_number_below_one():
    with pytest.raises(ShapeError):
        make().reset(N, trial=0)


def test_noise_is_truncated_at_three_sigma_with_std_near_sigma():
    sigma_w = 1.0
    noisy, clean = make(sigma_w=sigma_w, seed=3), make(sigma_w=0.0, seed=3)
    u = np.full(N, 185.0)
    ref = clean.run_trial(u).torque_meas
    w = np.concatenate([noisy.run_trial(u).torque_meas - ref for _ in range(25)])
    assert w.size == 25 * N
    assert np.abs(w).max() <= 3.0 * sigma_w + 1e-9
    # truncated at 3 sigma the std is 0.98658 sigma; 10^4 samples: se ~ 0.007
    assert np.std(w) == pytest.approx(0.98658 * sigma_w, abs=0.03)
    assert abs(np.mean(w)) < 0.05


def test_truncation_redraws_rather_than_clips():
    rng = np.random.default_rng(0)
    w = truncated_gaussian(rng, 2.0, 1.0, 50_000)
    assert np.abs(w).max() <= 2.0
    # clipping would pile ~32 % of the samples onto +-2.0; redrawing leaves none there
    assert np.count_nonzero(np.abs(w) == 2.0) == 0
    assert np.count_nonzero(np.abs(w) > 1.9) < 0.05 * w.size
    # std of a unit Gaussian truncated at +-1 is 0.5377
    assert np.std(w) == pytest.approx(2.0 * 0.5377, rel=0.02)


def test_zero_sigma_gives_exactly_zero_noise():
    plant = make(sigma_w=0.0, seed=9)
    rec = plant.run_trial(np.full(N, 185.0))
    assert np.all(plant.noise == 0.0)
    assert rec.torque_meas[0] == rec.torque_true[0]  # sensor at h(0), no noise
    noisy = make(sigma_w=1.0, seed=9)
    rec_n = noisy.run_trial(np.full(N, 185.0))
    np.testing.assert_allclose(rec_n.torque_meas - noisy.noise[:N], rec.torque_meas, rtol=0, atol=1e-12)


# ---- end stops ----

@pytest.mark.parametrize("current, stop", [(1200.0, 0.5e-3), (0.0, -0.5e-3)])
def test_end_stops_hold_under_extreme_currents(current, stop):
    plant = make(sigma_w=0.0)
    rec = plant.run_trial(np.full(N, current))
    assert np.all(np.abs(rec.spool_pos) <= 0.5e-3)
    assert np.any(rec.spool_pos == stop)  # it does reach the stop, so the clamp is exercised
    assert np.all(rec.piston_pos >= 0.0)
    assert np.all(np.isfinite(rec.chamber_pressure))


def test_piston_stays_at_zero_when_draining_from_rest():
    plant = make(sigma_w=0.0)
    rec = plant.run_trial(np.zeros(50))
    assert np.all(rec.piston_pos == 0.0)  # clamped: without the stop it would go negative


def test_end_stop_zeroes_outward_spool_velocity():
    plant = make(sigma_w=0.0)
    # start exactly at the stop, moving outward fast
    plant.state = [0.5e-3, 0.5e-3, 0.5, 1.2e5, 2.0]
    plant.step(1200.0)
    x_p, x_s, v_s, _, _ = plant.state
    assert x_s == 0.5e-3 and v_s == 0.0
    plant.state = [0.5e-3, -0.5e-3, -0.5, 0.0, 2.0]
    plant.step(0.0)
    _, x_s, v_s, _, _ = plant.state
    assert x_s == -0.5e-3 and v_s == 0.0


# ---- validation ----

@pytest.mark.parametrize("bad", [
    np.zeros((2, N)), np.zeros(0), np.array(["a"] * N), np.full(N, np.nan),
    np.array([1 + 1j] * N), np.array([None] * N),
])
def test_run_trial_refuses_bad_current(bad):
    with pytest.raises(ShapeError):
        make().run_trial(bad)


def test_integer_current_is_accepted_as_float():
    rec = make(sigma_w=0.0).run_trial(np.full(N, 185, dtype=np.int64))
    assert isinstance(rec, TrialRecord) and len(rec) == N
    assert rec.piston_pos.dtype == np.float64


@pytest.mark.parametrize("kwargs", [
    dict(kernel="fast"), dict(Ts=0.0), dict(Ts=float("nan")), dict(sigma_w=-1.0),
    dict(truncate_sigmas=0.0),
])
def test_constructor_refuses_bad_arguments(kwargs):
    base = dict(Ts=TS, sigma_w=1.0, truncate_sigmas=3.0, seed=0)
    base.update(kwargs)
    with pytest.raises(ConfigError):
        BenchmarkPlant(NOMINAL, PlantSettings(), **base)


def test_step_refuses_non_finite_current():
    with pytest.raises(ShapeError):
        make().step(float("inf"))


def test_run_trial_ignores_a_state_set_before_it():
    plant, fresh = make(sigma_w=0.0), make(sigma_w=0.0)
    plant.state = [1.0e-3, 0.0, 0.0, 0.0, 5.0]
    u = np.full(N, 185.0)
    np.testing.assert_array_equal(plant.run_trial(u).piston_pos, fresh.run_trial(u).piston_pos)
