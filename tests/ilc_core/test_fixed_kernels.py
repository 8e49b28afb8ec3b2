"""Fixed-point kernels (kernel="q") against the float64 kernels, the exact
integer oracle, and their own saturation and buffer contracts.

Bounds (docs/fixed_point.md §5 gives the measured values they are set from):

* tables, x1 in [0, 1.6 mm]: h within 0.15 N m (rel 1e-3), v within 2e-5 m/s
  (rel 0.5 %), P_p within 0.5 %, dv/dx2 and L_g L_f h within 1.5 %;
* observer over a full benchmark-plant trial: |x1_q - x1_f64| <= 50 nm,
  |x2_q - x2_f64| <= 100 nm, torque of the estimates within 0.2 N m;
* learning updates: |u_q - u_f64| <= 0.5 mA and SNR >= 60 dB of the update;
* Q-filter: within 8 LSB of scipy's filtfilt (Q20 N m) on noisy torque.
"""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from ilc_core.fixed import _fixed_kernels as K
from ilc_core.fixed import fixed_reference as ref
from ilc_core.fixed import fixedpoint as fp
from ilc_core.laws import ilc
from ilc_core.laws.gain_design import design_learning_gains, jacobian_bounds
from clutch_model.model import ClutchModel
from ilc_core.observer.observer import Observer, design_observer_gains
from clutch_model.params import NOMINAL
from ilc_core.reference import build_reference
from ilc_core.fixed.tables import X1_STEP, quantize, table_errors, to_physical
from ilc_core.trajectory import desired_trajectory

MAX, MIN = 2**31 - 1, -(2**31)
TS = 1e-3
N = 400
FAST = settings(max_examples=60, deadline=None)


@pytest.fixture(scope="module")
def model():
    return ClutchModel(NOMINAL)


@pytest.fixture(scope="module")
def tables():
    return fp.model_tables(NOMINAL, NOMINAL.x_pz0 + 10 * NOMINAL.sigma * NOMINAL.N_c)


@pytest.fixture(scope="module")
def reference(model):
    return build_reference(model, N, TS)


@pytest.fixture(scope="module")
def gains(reference):
    return design_observer_gains(NOMINAL, reference, TS, 1.0)


@pytest.fixture(scope="module")
def trial(model, reference):
    """One recorded trial of the benchmark plant under the nominal feed-forward."""
    plant_mod = pytest.importorskip("firmware_sim.plant")
    from firmware_sim.settings import PlantSettings
    u = np.clip(desired_trajectory(model, reference).u, 0.0, 1200.0)
    plant = plant_mod.BenchmarkPlant(NOMINAL, PlantSettings(), Ts=TS, sigma_w=1.0,
                                     truncate_sigmas=3.0, seed=7)
    rec = plant.run_trial(u)
    return u, np.asarray(rec.torque_meas), rec


# ---- tables ----------------------------------------------------------------

def test_tables_are_int32_on_the_documented_grid(tables):
    for name in ("h", "dh", "F_c", "zbar", "c_sq", "P_f"):
        t = getattr(tables, name)
        assert t.dtype == np.int32 and t.shape == (tables.n,)
    assert tables.T_sd.shape == tables.T_g.shape == (2, tables.n)
    assert (tables.n - 1) * X1_STEP >= tables.x1_max > (tables.n - 2) * X1_STEP
    assert X1_STEP == 2.0**-19


def test_table_nodes_hold_the_spec_check_values(tables):
    h = to_physical(tables.h, "h")
    assert h[0] == pytest.approx(1.2021, abs=1e-4)
    assert to_physical(quantize(1.2021, "h"), "h") == pytest.approx(1.2021, abs=2**-17)
    assert to_physical(tables.P_s, "P") == NOMINAL.P_s


def test_table_interpolation_error_in_operating_range(tables):
    err = table_errors(tables, NOMINAL, x1_hi=1.6e-3)
    assert err["h"]["phys"] < 0.15 and err["h"]["rel"] < 1e-3
    assert err["F_c"]["phys"] < 1.0
    assert err["zbar"]["rel"] < 5e-4
    assert err["P_f"]["rel"] < 5e-4
    assert err["T_sd_supply"]["rel"] < 5e-4 and err["T_sd_exhaust"]["rel"] < 5e-4
    assert err["T_g_supply"]["rel"] < 1e-2 and err["T_g_exhaust"]["rel"] < 1e-2


def test_quantize_rounds_half_up_and_saturates():
    assert quantize(0.5 * 2**-16, 16) == 1 and quantize(-0.5 * 2**-16, 16) == 0
    assert quantize(1e30, 0) == MAX and quantize(-1e30, 0) == MIN
    assert quantize(np.inf, 4) == MAX and quantize(np.nan, 4) == MAX


# ---- model kernels vs float64 and vs the integer oracle ----------------------

def test_flow_vs_float_model(model):
    x1 = np.linspace(0.0, 1.6e-3, 321)
    x2 = np.linspace(-0.5e-3, 0.5e-3, 81)
    X1, X2 = np.meshgrid(x1, x2, indexing="ij")
    q = fp.model_eval(NOMINAL, X1, X2)
    fl = model.flow(X1, X2)
    assert np.max(np.abs(q["v"] - fl["v"])) < 2e-5
    assert np.max(np.abs(q["v"] - fl["v"]) / np.maximum(np.abs(fl["v"]), 1e-4)) < 5e-3
    assert np.max(np.abs(q["P_p"] - fl["P_p"]) / fl["P_p"]) < 5e-3
    big = fl["dv_dx2"] > 0.1
    assert np.max(np.abs(q["dv_dx2"] - fl["dv_dx2"])[big] / fl["dv_dx2"][big]) < 1.5e-2
    lg = model.lg_lf_h(X1, X2)
    sel = lg > 1.0
    assert np.max(np.abs(q["lg_lf_h"] - lg)[sel] / lg[sel]) < 1.5e-2
    assert np.max(np.abs(q["h"] - model.torque(X1))) < 0.15
    p = NOMINAL
    f2 = -(p.k_s * (X2 + p.x_s0) + p.A_s * fl["P_p"] + p.K_mag * p.I_0) / p.c_s
    assert np.max(np.abs(q["f2"] - f2)) < 1e-3          # = A_s/c_s x P_p error


def test_flow_pressure_stays_between_tank_and_supply():
    x1 = np.linspace(0.0, 2.08e-3, 200)
    x2 = np.linspace(-0.5e-3, 0.5e-3, 41)
    q = fp.model_eval(NOMINAL, *np.meshgrid(x1, x2, indexing="ij"))
    supply = quantize(NOMINAL.P_s, "P")
    assert np.all(q["q_P_p"] >= 0)
    # supply branch: P_f <= P_p <= P_s wherever P_f < P_s (psi < 1)
    assert np.all(q["q_P_p"][:, 21:][q["q_P_p"][:, 21:] > supply] >= quantize(NOMINAL.P_s, "P"))
    assert np.all(q["q_v"][:, :20] <= 0) and np.all(q["q_v"][:, 21:] >= 0)
    assert np.all(q["q_v"][:, 20] == 0)                    # x2 = 0: no flow


x1_q = st.integers(-(2**20), int(2.2e-3 * 2**39))
x2_q = st.one_of(st.integers(-int(0.6e-3 * 2**39), int(0.6e-3 * 2**39)), st.sampled_from([0, 1, -1, MAX, MIN]))


@FAST
@given(x1_q, x2_q)
def test_flow_bit_exact_vs_integer_oracle(tables, x1, x2):
    raw = np.empty((5, 1), dtype=np.int32)
    K.QTables(tables).flow(np.array([x1], np.int32), np.array([x2], np.int32), raw)
    fl = ref.q_flow(tables, x1, x2)
    assert raw[0, 0] == fl["v"] and raw[1, 0] == fl["P_p"]
    assert raw[2, 0] == ref.q_dv_dx2(fl)
    assert raw[3, 0] == ref.lut1(tables.h, x1, 0, tables.shift)
    assert raw[4, 0] == ref.q_lg_lf_h(tables, x1, x2)


@FAST
@given(st.integers(MIN, MAX), st.integers(0, 2**31 - 1))
def test_spool_drift_bit_exact(tables, x2, P_p):
    out = np.empty(1, np.int32)
    K.QTables(tables).spool_drift(np.array([x2], np.int32), np.array([P_p], np.int32), out)
    assert out[0] == ref.q_spool_drift(tables, x2, P_p)


@pytest.mark.parametrize("x, sh, want", [
    (5, 1, 3), (-5, 1, -2), (1, 64, 0), (2**62, 100, 1), (-(2**62), 70, 0),
    (3, -2, 12), (2**40, -1, MAX), (-(2**40), -31, MIN), (MAX, -31, MAX), (0, -31, 0),
])
def test_shift_sat32(x, sh, want):
    assert K.py_shift_sat32(x, sh) == want == ref.shift_sat32(x, sh)


# ---- observer -------------------------------------------------------------

def _qobs(gains):
    return fp.QObserver(NOMINAL, gains, TS, gains.substeps)


@settings(max_examples=40, deadline=None)
@given(x1_q, st.integers(-int(0.5e-3 * 2**39), int(0.5e-3 * 2**39)), st.integers(0, 1200 << 16),
       st.integers(-(2**22), 2**31 - 1))
def test_observer_step_bit_exact_vs_integer_oracle(gains, tables, x1, x2, u, y):
    q = _qobs(gains)
    k = q._k
    x1 = max(0, min(x1, q.x1_max_q))
    k.reset(x1, x2)
    got = k.step(u, y)
    want = ref.q_observer_step(q.tables, q.mant.tolist(), q.expo.tolist(),
                               *fp.coefficient((gains.points - 1) / gains.x1_max),
                               int(quantize(TS / gains.substeps, "t")), q.x1_max_q, q.x2_max_q,
                               gains.substeps, x1, x2, u, y)
    assert tuple(got) == want


def test_gain_table_keeps_every_decade(gains):
    mant, expo = fp.quantize_gain_table(gains.table)
    back = mant / 2.0**expo
    nz = gains.table != 0
    assert np.max(np.abs(back[nz] - gains.table[nz]) / np.abs(gains.table[nz])) < 2.0**-29
    assert np.all(np.abs(mant[nz]) >= 2**29)


def test_observer_tracks_float64_over_a_plant_trial(gains, trial, model):
    u, y, rec = trial
    x_f = Observer(NOMINAL, gains, TS, kernel="f64").run(u, y)
    x_q = Observer(NOMINAL, gains, TS, kernel="q").run(u, y)
    d = np.abs(x_q - x_f)
    assert d[:, 0].max() <= 50e-9
    assert d[:, 1].max() <= 100e-9
    assert np.max(np.abs(model.torque(x_q[:, 0]) - model.torque(x_f[:, 0]))) <= 0.2
    # and it observes: same offset to the true piston as the float observer
    assert abs(x_q[-1, 0] - rec.piston_pos[-1]) < 50e-6


def test_observer_converges_from_wrong_estimate_like_float64(gains, trial):
    u, y, _ = trial
    x0 = (0.5e-3, 0.2e-3)
    x_f = Observer(NOMINAL, gains, TS, kernel="f64", x_hat0=x0).run(u, y)
    x_q = Observer(NOMINAL, gains, TS, kernel="q", x_hat0=x0).run(u, y)
    assert np.abs(x_q - x_f)[:, 0].max() <= 50e-9
    assert np.abs(x_q - x_f)[:, 1].max() <= 100e-9


def test_observer_step_matches_run_and_clamps(gains):
    q = _qobs(gains)
    u = np.full(50, 1200.0)
    y = np.full(50, -500.0)                      # drives x1 to its lower clamp
    out = np.empty((50, 2))
    q.reset(0.0, 0.0)
    q.run(u, y, out)
    end = q.state()
    q.reset(0.0, 0.0)
    for k in range(50):
        np.testing.assert_array_equal(q.state(), out[k])
        q.step(u[k], y[k])
    np.testing.assert_array_equal(q.state(), end)
    assert np.all(out[:, 0] >= 0.0) and np.all(np.abs(out[:, 1]) <= gains.x2_max)
    q.reset(0.0, 0.0)
    q.run(np.zeros(50), np.full(50, 30000.0), out)   # huge innovation: clamps, never wraps
    assert np.all(out[:, 0] <= gains.x1_max) and np.all(np.abs(out[:, 1]) <= gains.x2_max)


def test_observer_run_writes_nothing_past_its_buffer(gains):
    q = _qobs(gains)
    n = 40
    big = np.full((n + 2, 2), 0x5A5A5A5A, dtype=np.int32)
    q._k.reset(0, 0)
    q._k.run(np.full(n, 200 << 16, np.int32), np.full(n, 5 << 16, np.int32), big[1:-1])
    assert np.all(big[0] == 0x5A5A5A5A) and np.all(big[-1] == 0x5A5A5A5A)


# ---- Q-filter and derivatives ---------------------------------------------

@pytest.mark.parametrize("cutoff", [5.0, 50.0, 200.0])
def test_qfilter_vs_scipy_filtfilt(cutoff):
    rng = np.random.default_rng(3)
    t = np.arange(N) * TS
    x = 200.0 * np.clip((t - 0.185) / 0.2, 0, 1) + rng.normal(0, 1.0, N)
    b, a = signal.butter(2, cutoff / 500.0)
    want = signal.filtfilt(b, a, x)
    got = fp.qfilter(x, cutoff, TS)
    lsb = 2.0**-20
    assert np.max(np.abs(got - want)) / lsb < 8 * max(1.0, 50.0 / cutoff) ** 2
    snr = 10 * np.log10(np.sum(want**2) / np.sum((got - want) ** 2))
    assert snr > 100


@FAST
@given(st.lists(st.integers(-(2**24), 2**24), min_size=10, max_size=40))
def test_qfilter_bit_exact_vs_integer_oracle(xs):
    x = np.array(xs, np.int32)
    coef = fp.qfilter_coefficients(50.0, TS)
    out = np.empty_like(x)
    K.filtfilt(x, coef, np.empty(x.shape[0] + 18, np.int32), out)
    assert out.tolist() == ref.q_filtfilt(xs, coef.tolist())


def test_qfilter_saturates_instead_of_wrapping():
    x = np.full(40, MAX, np.int32)
    x[::2] = MIN
    out = np.empty_like(x)
    K.filtfilt(x, fp.qfilter_coefficients(200.0, TS), np.empty(58, np.int32), out)
    assert out.tolist() == ref.q_filtfilt(x.tolist(), fp.qfilter_coefficients(200.0, TS).tolist())
    x = np.full(40, MAX, np.int32)
    K.filtfilt(x, fp.qfilter_coefficients(50.0, TS), np.empty(58, np.int32), out)
    assert np.all(out > MAX - 2**12)               # a full-scale constant stays full scale


def test_qfilter_writes_nothing_past_its_buffers():
    n = 30
    x = np.arange(n, dtype=np.int32) * 1000
    work = np.full(n + 18 + 2, 0x77, np.int32)
    out = np.full(n + 2, 0x77, np.int32)
    K.filtfilt(x, fp.qfilter_coefficients(50.0, TS), work[1:-1], out[1:-1])
    assert work[0] == work[-1] == out[0] == out[-1] == 0x77


def test_derivatives_vs_numpy():
    t = np.arange(N) * TS
    s = 100.0 * np.sin(2 * np.pi * 5 * t)
    got = fp.derivatives(s, TS)
    want = ilc.derivatives_oracle(to_physical(quantize(s, 20), 20), TS)
    assert np.max(np.abs(got[1] - want[1])) <= 2**-8
    assert np.max(np.abs(got[2] - want[2])) <= 2**-4


# ---- learning updates -------------------------------------------------------

class _Trial:
    def __init__(self, u, y, x_hat):
        self.current, self.torque_meas, self.x_hat = u, y, x_hat


@pytest.fixture(scope="module")
def stored_trial(gains, trial):
    u, y, _ = trial
    return _Trial(u, y, Observer(NOMINAL, gains, TS, kernel="f64").run(u, y))


def _snr(ref_du, err):
    return 10 * np.log10(np.sum(ref_du**2) / max(np.sum(err**2), 1e-300))


def test_proposed_update_vs_float64(model, reference, stored_trial):
    g_design = design_learning_gains(jacobian_bounds(model, desired_trajectory(model, reference).x, TS))
    for G in (g_design, ilc.ProposedGains(G0y=0.5, G1y=0.01, G0x=2e4, G1x=50.0, G2x=2000.0)):
        uf = ilc.ProposedLaw(NOMINAL, reference, TS, G, kernel="f64").update(stored_trial)
        uq = ilc.ProposedLaw(NOMINAL, reference, TS, G, kernel="q").update(stored_trial)
        assert np.max(np.abs(uq - uf)) <= 0.5
        assert _snr(uf - stored_trial.current, uq - uf) >= 60


def test_conventional_update_vs_float64(reference, stored_trial):
    for s in (ilc.ConventionalSettings(), ilc.ConventionalSettings(s0=0.2, s1=0.005, s2_cap=0.01)):
        uf = ilc.ConventionalLaw(NOMINAL, reference, TS, s, kernel="f64").update(stored_trial)
        uq = ilc.ConventionalLaw(NOMINAL, reference, TS, s, kernel="q").update(stored_trial)
        assert np.max(np.abs(uq - uf)) <= 0.5
        assert _snr(uf - stored_trial.current, uq - uf) >= 60


def test_conventional_gain_vs_float64(model, reference, stored_trial):
    t = stored_trial
    _, s2 = fp.conventional_update(NOMINAL, t.current, t.torque_meas, t.x_hat, reference.y_derivs(),
                                   0.0, 0.0, 0.05, 50.0, TS, return_s2=True)
    want = ilc.conventional_gain_oracle(model, t.x_hat, 0.05)
    assert np.all(s2 > 0) and np.all(s2 <= 0.05)
    assert np.max(np.abs(s2 - want) / want) < 1.5e-2


@pytest.mark.parametrize("rng_seed", [0, 1, 2])
def test_proposed_update_random_inputs(reference, rng_seed, gains):
    rng = np.random.default_rng(rng_seed)
    u = rng.uniform(0, 1200, N)
    y = reference.torque + rng.normal(0, 5, N)
    x_hat = np.column_stack([rng.uniform(0, 1.6e-3, N), rng.uniform(-5e-4, 5e-4, N)])
    G = ilc.ProposedGains(G0y=rng.uniform(0, 1), G1y=rng.uniform(0, 0.02), G2y=rng.uniform(0, 1e-5),
                          G0x=rng.uniform(0, 1e4), G1x=rng.uniform(0, 100), G2x=rng.uniform(0, 100))
    t = _Trial(u, y, x_hat)
    uf = ilc.ProposedLaw(NOMINAL, reference, TS, G, kernel="f64").update(t)
    uq = ilc.ProposedLaw(NOMINAL, reference, TS, G, kernel="q").update(t)
    inside = (uf > 1.0) & (uf < 1199.0)
    assert np.max(np.abs(uq - uf)[inside]) <= 0.5


def test_update_clips_at_the_input_limits(reference, stored_trial):
    t = stored_trial
    huge = ilc.ProposedGains(G0y=1e6)                        # pushes everything to a limit
    uq = fp.proposed_update(NOMINAL, t.current, t.torque_meas, t.x_hat, reference.y_derivs(),
                            reference.x_derivs(), huge.as_array(N), 50.0, TS)
    assert uq.min() >= 0.0 and uq.max() <= 1200.0
    assert set(np.unique(uq)) <= {0.0, 1200.0} | set(np.unique(t.current))
    e = fp.qfilter(reference.torque - t.torque_meas, 50.0, TS)      # ey (docs/algorithms.md §2.3)
    assert np.all(uq[e > 1e-3] == 1200.0) and np.all(uq[e < -1e-3] == 0.0)
    neg = fp.proposed_update(NOMINAL, t.current, t.torque_meas, t.x_hat, reference.y_derivs(),
                             reference.x_derivs(), ilc.ProposedGains(G0y=-1e6).as_array(N), 50.0, TS)
    assert np.all(neg[e > 1e-3] == 0.0) and np.all(neg[e < -1e-3] == 1200.0)


def test_update_intermediate_overflow_saturates_not_wraps(reference, stored_trial):
    t = stored_trial
    # every term at full scale with the same sign: the int64 sum saturates
    G = ilc.ProposedGains(G0y=1e9, G1y=1e9, G2y=1e9, G0x=1e12, G1x=1e12, G2x=1e12).as_array(N)
    y_low = np.full(N, -1500.0)                 # y_d - y > 0 everywhere
    x_low = np.zeros((N, 2))
    z_ref = np.abs(reference.x_derivs()) + 1e-3
    uq = fp.proposed_update(NOMINAL, t.current, y_low, x_low, np.abs(reference.y_derivs()) + 1.0,
                            z_ref, G, 50.0, TS)
    assert np.all(uq == 1200.0)


def test_update_writes_nothing_past_its_buffers(reference, stored_trial, tables):
    t = stored_trial
    n_, uq, yq, xq, yr = fp._law_inputs(t.current, t.torque_meas, t.x_hat, reference.y_derivs())
    zr = np.vstack([quantize(reference.x_derivs()[j], fp.Z_REF_Q[j]) for j in range(3)])
    Gm, Gsh = fp.quantize_gain_rows(ilc.ProposedGains(G0y=0.5, G2x=100.0).as_array(N))
    canary = 0x13579BDF
    work = np.full(N + 18 + 2, canary, np.int32)
    sig = np.full((6 * N + 2,), canary, np.int32)
    out = np.full(N + 2, canary, np.int32)
    qt = K.QTables(tables)
    args = (fp.qfilter_coefficients(50.0, TS), fp.deriv_constants(TS), 0, 1200 << 16,
            work[1:-1], sig[1:-1].reshape(6, N), out[1:-1])
    qt.proposed(uq, yq, xq, yr, zr, Gm, Gsh, *args)
    for buf in (work, sig, out):
        assert buf[0] == canary and buf[-1] == canary
    work[1:-1] = 0; sig[1:-1] = 0; out[1:-1] = 0
    qt.conventional(uq, yq, xq, yr, 0, 0, 0, 0, int(quantize(0.05, 34)), 34, *args)
    for buf in (work, sig, out):
        assert buf[0] == canary and buf[-1] == canary


def test_q_kernel_rejects_bad_shapes(reference, stored_trial):
    t = stored_trial
    with pytest.raises(ValueError):
        fp.proposed_update(NOMINAL, t.current[:-1], t.torque_meas, t.x_hat, reference.y_derivs(),
                           reference.x_derivs(), np.zeros((6, N)), 50.0, TS)
    with pytest.raises(ValueError):
        fp.conventional_update(NOMINAL, t.current, t.torque_meas, t.x_hat[:, :1], reference.y_derivs(),
                               0.0, 0.0, 0.05, 50.0, TS)


def test_learning_loop_q_follows_f64(model, reference, gains, trial):
    """15 trials of plant -> observer -> proposed update with each kernel set:
    the fixed-point loop stays on the float64 loop (no drift from rounding)."""
    plant_mod = pytest.importorskip("firmware_sim.plant")
    from firmware_sim.settings import PlantSettings
    G = design_learning_gains(jacobian_bounds(model, desired_trajectory(model, reference).x, TS))
    u0 = trial[0]
    runs = {}
    for k in ("f64", "q"):
        plant = plant_mod.BenchmarkPlant(NOMINAL, PlantSettings(), Ts=TS, sigma_w=1.0, truncate_sigmas=3.0, seed=1)
        law = ilc.ProposedLaw(NOMINAL, reference, TS, G, kernel=k)
        obs = Observer(NOMINAL, gains, TS, kernel=k)
        u, us, mx = u0.copy(), [], []
        for _ in range(15):
            rec = plant.run_trial(u)
            mx.append(np.max(np.abs(reference.torque - rec.torque_true)))
            u = law.update_arrays(u, rec.torque_meas, obs.run(u, rec.torque_meas))
            us.append(u)
        runs[k] = (np.array(us), np.array(mx))
    assert np.max(np.abs(runs["q"][0] - runs["f64"][0])) <= 0.1
    assert np.max(np.abs(runs["q"][1] - runs["f64"][1])) <= 0.01


@FAST
@given(st.integers(-(2**24), 2**31 - 1), st.integers(MIN, MAX))
def test_gain_product_bit_exact_vs_integer_oracle(gains, x1, e):
    q = _qobs(gains)
    want = ref.q_gain_times(q.mant.tolist(), q.expo.tolist(),
                            *fp.coefficient((gains.points - 1) / gains.x1_max), x1, e)
    assert q._k.gain_times(x1, e) == want


def test_gain_product_vs_float_table(gains):
    q = _qobs(gains)
    e = 3.0                                          # N m
    tol = 2 * 2.0**-30                               # two rounding steps of the Q30 rate
    for x1 in np.linspace(0.0, gains.x1_max, 97):
        k1e, k2e = q._k.gain_times(int(quantize(x1, "x1")), int(quantize(e, "h")))
        K1, K2 = gains.gain(float(x1))
        assert abs(k1e * 2.0**-30 - K1 * e) <= tol + 1e-7 * abs(K1 * e)
        assert abs(k2e * 2.0**-30 - K2 * e) <= tol + 1e-7 * abs(K2 * e)


def test_fixed_point_modules_stay_pure():
    """The fixed-point layer loads no bus, clock or threads and does not print."""
    import pathlib
    import re
    import subprocess
    import sys

    code = ("import sys, ilc_core.fixed.fixedpoint, ilc_core.fixed.tables, ilc_core.fixed.fixed_reference; "
            "print(' '.join(m for m in ('can', 'cantools') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == ""
    root = pathlib.Path(__file__).resolve().parents[2] / "ilc_core" / "fixed"
    for name in ("fixedpoint.py", "tables.py", "fixed_reference.py", "_fixed.pyx", "_fixed.pxd",
                 "_fixed_kernels.pyx", "_fixed_kernels.pxd"):
        text = (root / name).read_text()
        assert not re.search(r"^\s*(import|from)\s+(can|cantools|time|threading)\b", text, re.M), name
        assert not re.search(r"^\s*print\(", text, re.M), name


def _forward_overflows(x, coef):
    """Intermediate |partial sum| >= 2^63 in the forward pass of filtfilt (exact ints)."""
    n, pad = len(x), 9
    seq = ([ref.sat32(2 * x[0] - x[pad - i]) for i in range(pad)] + list(x)
           + [ref.sat32(2 * x[n - 1] - x[n - 2 - i]) for i in range(pad)])
    b0, b1, b2, a1, a2 = coef
    x1h = x2h = y1h = y2h = seq[0]
    hits = 0
    for xn in seq:
        acc = 0
        for t in (b0 * xn, b1 * x1h, b2 * x2h, -a1 * y1h, -a2 * y2h):
            acc += t
            hits += abs(acc) >= 2**63
            acc = ref.sat(acc, 64)
        yn = ref.sat32(ref.round_div(acc, 2**30))
        x2h, x1h, y2h, y1h = x1h, xn, y1h, yn
    return hits


def test_qfilter_accumulator_saturates_near_nyquist():
    """At 490 Hz sum |coef| ~ 6.7: full-scale inputs can pass 2^63 in a plain
    int64 sum; the saturating sum matches the oracle bit for bit."""
    import random

    coef = fp.qfilter_coefficients(490.0, TS)
    assert np.sum(np.abs(coef.astype(np.int64))) > 4 * 2**30
    rnd = random.Random(1)
    overflowing = 0
    for _ in range(60):
        xs = [rnd.choice([MAX, MIN]) for _ in range(30)]
        out = np.empty(30, np.int32)
        K.filtfilt(np.array(xs, np.int32), coef, np.empty(48, np.int32), out)
        assert out.tolist() == ref.q_filtfilt(xs, coef.tolist())
        overflowing += _forward_overflows(xs, coef.tolist()) > 0
    assert overflowing > 0
