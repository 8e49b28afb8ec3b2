"""Learning-gain design of paper §3.1 and the convergence factor rho (docs/algorithms.md §4)."""
import json

import numpy as np
import pytest

from clutch_ilc import cli
from clutch_model.params import NOMINAL
from ilc_core.errors import ShapeError
from ilc_core.laws.gain_design import check_gains, convergence_factor, design_learning_gains, jacobian_bounds
from ilc_core.laws.ilc import ProposedGains
from clutch_model.model import ClutchModel
from clutch_model.nominal_sim import NominalPlant
from ilc_core.reference import build_reference
from ilc_core.trajectory import desired_trajectory

TS = 1e-3
MODEL = ClutchModel(NOMINAL)
REF = build_reference(MODEL, 400, TS)
DESIRED = desired_trajectory(MODEL, REF)
BOUNDS = jacobian_bounds(MODEL, DESIRED.x, TS)
GAINS = design_learning_gains(BOUNDS)


def test_desired_trajectory_reproduces_the_reference():
    """The operating range is a real trajectory: u_d on the nominal model tracks y_d."""
    rec = NominalPlant(NOMINAL, TS).run_trial(DESIRED.u)
    assert np.abs(rec.piston_pos - REF.piston_position).max() < 25e-6
    assert np.abs(rec.torque_true - REF.torque).max() < 5.0
    fl = MODEL.flow(DESIRED.x[:, 0], DESIRED.x[:, 1])
    np.testing.assert_allclose(fl["v"], REF.piston_velocity, rtol=1e-9, atol=1e-12)


def test_gains_follow_the_paper_formulas():
    """Recomputed here from the model directly (sup over the ticks, trapezoid integral)."""
    x1, x2 = DESIRED.x[:, 0], DESIRED.x[:, 1]
    h1 = MODEL.torque_d1(x1)
    h2 = np.abs(MODEL.torque_d2(x1))
    fl = MODEL.flow(x1, x2)
    b = fl["dv_dx2"]
    integral = np.trapezoid(b, dx=TS)
    g, T = NOMINAL.g, 0.4
    assert GAINS.G0y == pytest.approx(1.0 / (h1.max() * integral * g * T), rel=1e-9)
    assert GAINS.G1y == pytest.approx(1.0 / ((h2.max() * fl["v"].max() * integral + h1.max() * b.max()) * g * T),
                                      rel=1e-9)
    assert GAINS.G2x == pytest.approx(1.0 / (b.max() * g), rel=1e-9)
    assert GAINS.G2y == GAINS.G0x == GAINS.G1x == 0.0
    # the magnitudes the reproduction has to live with
    assert 5e-5 < GAINS.G0y < 7e-5 and 1e-7 < GAINS.G1y < 3e-7 and 30 < GAINS.G2x < 37


def test_designed_gains_give_rho_below_one_along_the_trial():
    rep = convergence_factor(BOUNDS, GAINS)
    assert rep.rho[0] == pytest.approx(1.0)   # no input reaches y(0)
    assert rep.max < 1.0
    assert rep.argmax >= 1 and rep.t_max == pytest.approx(rep.argmax * TS)
    assert check_gains(BOUNDS, GAINS) == []


def test_rho_along_another_trajectory():
    """rho on a trial the designer did not see: the nominal model under a constant current."""
    rec = NominalPlant(NOMINAL, TS).run_trial(np.full(400, 185.0))
    bounds = jacobian_bounds(MODEL, np.column_stack([rec.piston_pos, rec.spool_pos]), TS)
    rep = convergence_factor(bounds, GAINS)
    assert rep.rho.shape == (400,) and np.all(np.isfinite(rep.rho))
    assert rep.max < 1.0


@pytest.mark.parametrize("gains, name", [
    (ProposedGains(G0y=2 * GAINS.G0y, G1y=GAINS.G1y, G2x=GAINS.G2x), "G0y"),
    (ProposedGains(G0y=GAINS.G0y, G1y=1.5 * GAINS.G1y, G2x=GAINS.G2x), "G1y"),
    (ProposedGains(G2x=1.01 * GAINS.G2x), "G2x"),
    (ProposedGains(G2x=-1.0), "negative"),
])
def test_violations_are_reported(gains, name):
    problems = check_gains(BOUNDS, gains)
    assert any(name in p for p in problems), problems


def test_rho_at_or_above_one_is_reported():
    gains = ProposedGains(G2x=3 * GAINS.G2x)
    rep = convergence_factor(BOUNDS, gains)
    assert rep.max == pytest.approx(2.0, rel=1e-6)  # at the sup of df1/dx2: |1 - 3|
    assert any("rho" in p for p in check_gains(BOUNDS, gains))


def test_refuses_bad_trajectory():
    with pytest.raises(ShapeError):
        jacobian_bounds(MODEL, np.zeros((400, 3)), TS)


def test_cli_gains_prints_the_design(capsys):
    assert cli.main(["gains", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["gains"]["G2x"] == pytest.approx(GAINS.G2x, rel=1e-9)
    assert out["rho"]["rho_max"] < 1.0 and out["violations"] == []
    assert cli.main(["gains"]) == 0
    text = capsys.readouterr().out
    assert "G0y" in text and "rho(t)" in text
