"""Plead (P-type with phase lead, docs/algorithms.md §3.3) in fixed point: the
C kernel of ilc_core/csrc (kernel="q") against the exact-integer oracle bit
for bit, against the float64 update within the quantisation, its clipping,
and the law's kernel switch."""
import numpy as np
import pytest

from ilc_core.errors import ConfigError
from ilc_core.fixed import _fixed_kernels as K
from ilc_core.fixed import fixed_reference as ref
from ilc_core.fixed import fixedpoint as fp
from ilc_core.fixed.tables import quantize
from ilc_core.laws.ilc import PleadLaw, PleadSettings, plead_update
from clutch_model.params import NOMINAL
from ilc_core.reference import build_reference
from clutch_model.model import ClutchModel

TS = 1e-3


@pytest.fixture(scope="module")
def reference():
    return build_reference(ClutchModel(NOMINAL), 400, TS)


def _trial(reference, seed):
    rng = np.random.default_rng(seed)
    n = reference.t.shape[0]
    u = np.clip(300.0 + 100.0 * np.sin(np.arange(n) / 40.0) + 5.0 * rng.standard_normal(n), 0, 1200)
    y = reference.torque + 3.0 * rng.standard_normal(n)
    return u, y


@pytest.mark.parametrize("seed, L, lead", [(0, 0.1, 20), (1, 0.7, 5), (2, 2.5, 0), (3, 0.3, 399)])
def test_plead_bit_exact_vs_integer_oracle(reference, seed, L, lead):
    u, y = _trial(reference, seed)
    n = u.shape[0]
    uq, yq, rq = quantize(u, "u"), quantize(y, 20), quantize(reference.torque, 20)
    coef = fp.qfilter_coefficients(10.0, TS)
    Lm, Lq = fp.coefficient(L)
    out = np.empty(n, np.int32)
    K.plead(uq, yq, rq, Lm, Lq + 4, lead, coef, 0, 1200 << 16, np.empty(n + 18, np.int32),
            np.empty(n, np.int32), out)
    want = ref.q_plead(uq.tolist(), yq.tolist(), rq.tolist(), Lm, Lq + 4, lead, coef.tolist(), 0, 1200 << 16)
    assert out.tolist() == want


@pytest.mark.parametrize("seed", [0, 1])
def test_plead_q_follows_float64(reference, seed):
    """Same update within 1e-3 mA (the Q16 current LSB is 1.5e-5 mA; the rest is
    the filter's output rounding at Q20 / Q16, a few LSB per pass)."""
    u, y = _trial(reference, seed)
    s = PleadSettings(L=0.1, lead_ticks=20, cutoff_hz=10.0)
    want = plead_update(u, y, reference.torque, s, TS)
    got = fp.plead_update(u, y, reference.torque, s.L, s.lead_ticks, s.cutoff_hz, TS)
    assert np.abs(got - want).max() < 1e-3
    assert np.abs(want - u).max() > 1.0      # the update moved the input: the comparison means something


def test_plead_q_clips_at_the_input_limits(reference):
    n = reference.t.shape[0]
    y = np.zeros(n)
    out = fp.plead_update(np.full(n, 1190.0), y, reference.torque, 5.0, 0, 10.0, TS)
    assert out.max() == 1200.0
    out = fp.plead_update(np.full(n, 5.0), reference.torque + 500.0, reference.torque, 5.0, 0, 10.0, TS)
    assert out.min() == 0.0


def test_plead_law_dispatches_on_kernel(reference):
    u, y = _trial(reference, 4)
    s = PleadSettings(L=0.5, lead_ticks=10, cutoff_hz=20.0)
    q = PleadLaw(reference, TS, s, kernel="q").update_arrays(u, y)
    np.testing.assert_array_equal(q, fp.plead_update(u, y, reference.torque, 0.5, 10, 20.0, TS))
    f = PleadLaw(reference, TS, s).update_arrays(u, y)
    assert 0 < np.abs(q - f).max() < 1e-3    # q really is the fixed-point path
    with pytest.raises(ConfigError):
        PleadLaw(reference, TS, s, kernel="f32")
    with pytest.raises(ConfigError):
        fp.plead_update(u, y, reference.torque, 0.5, -1, 20.0, TS)
