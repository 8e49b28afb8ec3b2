import numpy as np
import pytest

from clutch_ilc import metrics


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
