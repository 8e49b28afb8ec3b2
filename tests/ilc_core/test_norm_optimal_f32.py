"""The float32 norm-optimal kernel the Cortex-M4F runs (ilc_core/csrc/
f32_norm_optimal.c, kernel="f32") follows the float64 one: per update, and
(tests/clutch_ilc/test_target_kernel.py) over a 300-trial run.  If the law
changes in float64 only, these tests fail: the target cannot silently be left
behind.  Stated tolerance per update: |u_f32 - u_f64| <= 1e-3 max|du_f64|
(measured 4.3e-4 at w_u 0.3, w_d 5 and 3.2e-4 at w_u 1, w_d 0)."""
import numpy as np
import pytest

from clutch_model.params import NOMINAL
from ilc_core.errors import ConfigError
from ilc_core.laws.norm_optimal import (F32_TABLE_NODES, NormOptimalLaw, f32_table_values, f32_tables,
                                        lifted_model)
from tests.ilc_core.test_norm_optimal import REF, SUBSTEPS, TS, trial  # noqa: F401  (fixture)

REL_UPDATE = 1e-3


@pytest.mark.parametrize("w_u, w_d, beta", [(0.3, 5.0, 0.7), (1.0, 0.0, 1.0)])
def test_f32_update_follows_f64(trial, w_u, w_d, beta):  # noqa: F811
    u, y, x_hat = trial
    out = {k: NormOptimalLaw(NOMINAL, REF, TS, w_u=w_u, w_d=w_d, substeps=SUBSTEPS, kernel=k)
           .update_arrays(u, y, x_hat, beta=beta) for k in ("f64", "f32")}
    step = np.abs(out["f64"] - u).max()
    assert step > 1.0
    assert np.abs(out["f32"] - out["f64"]).max() <= REL_UPDATE * step
    assert np.any(out["f32"] != out["f64"])
    np.testing.assert_array_equal(out["f32"], out["f32"].astype(np.float32))  # computed in float32


def test_f32_linearisation_follows_f64(trial):  # noqa: F811
    x_hat = trial[2]
    A64, B64, C64 = lifted_model(NOMINAL, x_hat, TS, SUBSTEPS)
    f, n = np.float32, x_hat.shape[0]
    A, B, C = np.empty((n, 2, 2), f), np.empty((n, 2), f), np.empty(n, f)
    f32_tables(NOMINAL).lifted_model(x_hat.astype(f), f(TS / SUBSTEPS), SUBSTEPS, A, B, C)
    assert np.abs(A - A64).max() < 1e-2
    assert np.abs(B - B64).max() < 1e-3 * np.abs(B64).max()
    assert np.abs(C - C64).max() < 1e-3 * np.abs(C64).max()


def test_f32_tables_are_finite_float32():
    v = f32_table_values(NOMINAL)["tables"]
    assert sorted(v) == ["F0", "c", "dF0", "dc", "dh"]
    for name, t in v.items():
        assert t.dtype == np.float32 and t.shape == (F32_TABLE_NODES,) and np.all(np.isfinite(t)), name
    # the squeeze damping passes float32's range deep in the pack: saturated there, not inf
    assert v["c"].max() == np.float32(1e30)


def test_f32_is_a_norm_optimal_kernel_only():
    law = NormOptimalLaw(NOMINAL, REF, TS, w_u=1.0, kernel="f32")
    assert law.describe()["kernel"] == "f32" and law.describe()["kernel_run"] == "f32"
    with pytest.raises(ConfigError, match="kernel"):
        NormOptimalLaw(NOMINAL, REF, TS, w_u=1.0, kernel="f16")


def test_f32_weighted_update_follows_f64(trial):  # noqa: F811
    from ilc_core.laws.norm_optimal import end_weight
    u, y, x_hat = trial
    q = end_weight(400, 10.0, 3.0)
    out = {k: NormOptimalLaw(NOMINAL, REF, TS, w_u=1.0, w_d=30.0, substeps=SUBSTEPS, kernel=k, error_weight=q)
           .update_arrays(u, y, x_hat, beta=0.7) for k in ("f64", "f32")}
    step = np.abs(out["f64"] - u).max()
    assert step > 1.0 and np.abs(out["f32"] - out["f64"]).max() <= REL_UPDATE * step
