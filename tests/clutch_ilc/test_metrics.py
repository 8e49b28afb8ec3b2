import numpy as np
import pytest

from clutch_ilc.learning import metrics


def test_tracking_errors():
    ref = np.array([0.0, 1.0, 2.0, 3.0])
    true = np.array([0.0, 2.0, 2.0, 1.0])
    rmse, mx = metrics.tracking_errors(ref, true)
    assert rmse == pytest.approx(np.sqrt((1 + 4) / 4))
    assert mx == 2.0


def test_monotonic_definition():
    falling = 10 * 0.99 ** np.arange(300)
    assert metrics.is_monotonic(falling)
    bump = falling.copy()
    bump[100:110] *= 1.3  # a transient rise well above 5 % of the running minimum
    assert not metrics.is_monotonic(bump)
    small = falling.copy()
    small[100] *= 1.2     # one trial +20 % moves a 10-trial average by ~2 %: still monotonic
    assert metrics.is_monotonic(small)


def test_converged_and_roughness():
    assert metrics.converged_max_error(np.arange(20.0)) == pytest.approx(np.mean(np.arange(10.0, 20.0)))
    t = np.arange(400) * 1e-3
    assert metrics.input_roughness(np.full(400, 200.0), t) == 0.0
    zigzag = 200 + 5 * (-1.0) ** np.arange(400)
    assert metrics.input_roughness(zigzag, t) == pytest.approx(20.0)


def test_trials_to_threshold():
    # trial:       1     2    3    4    5    6    7
    m = np.array([28.0, 6.0, 4.0, 5.5, 1.9, 2.0, 1.5])
    assert metrics.trials_to(m, 5.0) == 5        # trial 4 rises above 5 again: counted from trial 5
    assert metrics.trials_to(m, 2.0) == 5        # "<=": trial 6 at exactly 2.0 stays in
    assert metrics.trials_to(m, 1.6) == 7
    assert metrics.trials_to(m, 1.0) is None     # never, the last trial is above
    assert metrics.trials_to(m, 30.0) == 1
    assert metrics.trials_to([], 5.0) is None
    assert metrics.trials_to([3.0, float("nan"), 1.0], 5.0) == 3   # a non-finite trial does not count


def test_max_error_at_and_trial_efficiency():
    m = list(np.linspace(20.0, 1.0, 12))
    assert metrics.max_error_at(m, 10) == m[9]
    assert metrics.max_error_at(m[:9], 10) is None
    with pytest.raises(ValueError):
        metrics.max_error_at(m, 0)
    eff = metrics.trial_efficiency([30.0, 12.0, 4.0, 6.0, 3.0, 1.5, 1.8, 1.9, 1.7, 1.2])
    assert eff == {"trials_to_5nm": 5, "trials_to_2nm": 6, "max_error_at_10": 1.2}
