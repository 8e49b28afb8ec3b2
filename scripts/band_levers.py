#!/usr/bin/env python3
"""The levers tried for learning over the tolerance band (docs/results.md,
"Learning over the band"): each one a variant of the norm-optimal law, run
on the first plant variants of SPEC §9 (spread 0.05, campaign seed 0) and
printed as the rows of the issue's table.

    .venv/bin/python scripts/band_levers.py --lever today --variants 20 --seeds 0
    .venv/bin/python scripts/band_levers.py --list

A lever is a function (cfg, setup) -> law; most are settings of the shipped
`NormOptimalLaw` (error weight, w_d, schedule), three are step rules that
were tried and not shipped (Kesten's rule, the noise-floor rule) and two
give the law the variant's true F_s and I_0 (an upper bound for model
updating).  Configuration, seeds and the rows are written to --out (JSON)
when given.  Not part of the package: an experiment, kept so that the
numbers in docs/results.md can be re-measured.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from multiprocessing import Pool
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from clutch_ilc.campaign.plan import CampaignSpec, plan_runs  # noqa: E402
from clutch_ilc.campaign.worker import _shared_for, row_metrics  # noqa: E402
from clutch_ilc.config.factory import make_plant  # noqa: E402
from clutch_ilc.config.loader import load_config  # noqa: E402
from clutch_ilc.learning.loop import run_learning  # noqa: E402
from clutch_ilc.learning.methods import build_method, norm_optimal_law  # noqa: E402
from ilc_core.laws import norm_optimal as NO  # noqa: E402
from ilc_core.laws.ilc import U_MAX, U_MIN, qfilter  # noqa: E402


def _law(cfg, setup, *, q=None, **no_settings):
    """The norm-optimal law of [norm_optimal] with some settings changed and an error weight q."""
    s = dataclasses.replace(cfg.norm_optimal, **no_settings)
    return norm_optimal_law(cfg, setup.reference, s, error_weight=q)


class Stepped:
    """A norm-optimal law whose step beta(t) (N,) comes from `rule(law, du, e)` after each trial."""
    name = "norm-optimal"

    def __init__(self, law, rule):
        self.law, self.rule = law, rule

    def describe(self):
        return {"name": "lever"}

    def update(self, trial):
        law = self.law
        e = qfilter(law.y_ref0 - trial.torque_meas, law.cutoff_hz, law.Ts)
        A, B, C = NO.lifted_model(law.params, trial.x_hat, law.Ts, law.substeps)
        sq = np.ones(law.n) if law.q is None else np.sqrt(law.q)
        du = NO.solve_step(A, B, C * sq, e * sq, law.w_u, law.w_d)
        return np.clip(trial.current + self.rule(law, du, e) * du, U_MIN, U_MAX)


def _phases(law):
    after = law.schedule.after(law.t)
    return after, [after < 0.5, after >= 0.5]


def kesten(c=1.0, metric="rms"):
    """Per phase: beta = 1 / (1 + n / c), n the updates after which the phase's
    measured error (rms) rose, or whose du turned against the last (du)."""
    state = {"n": np.zeros(2), "prev": None}

    def rule(law, du, e):
        after, masks = _phases(law)
        v = np.array([np.sqrt(np.mean(e[m] ** 2)) for m in masks]) if metric == "rms" else du
        if state["prev"] is not None:
            if metric == "rms":
                state["n"] += v > state["prev"]
            else:
                state["n"] += np.array([np.dot(v[m], state["prev"][m]) < 0 for m in masks])
        state["prev"] = v.copy()
        b = 1.0 / (1.0 + state["n"] / c)
        return b[0] + (b[1] - b[0]) * after
    return rule


def noise_floor(kappa=1.5, c=1.0, decay=1.0, per_phase=False):
    """beta = 1 / (1 + n / c)^decay, n the updates at the noise floor: the weighted
    energy of the measured error J = sum q e^2 at most kappa times what the
    measurement noise alone leaves, sigma_w^2 var_trunc sum q |F_k|^2 2 / (2 - beta)
    (F the Q-filter's rows; 2 / (2 - beta): the noise of the last update)."""
    state = {}

    def rule(law, du, e):
        after, masks = _phases(law)
        masks = masks if per_phase else [np.ones(law.n, bool)]
        if not state:
            F = np.column_stack([qfilter(np.eye(law.n)[:, j], law.cutoff_hz, law.Ts) for j in range(law.n)])
            var = 1.0 * 0.97334 * np.sum(F ** 2, axis=1)        # sigma_w = 1 N m, truncated at 3 sigma
            q = np.ones(law.n) if law.q is None else law.q
            state.update(q=q, floor=np.array([np.sum((q * var)[m]) for m in masks]),
                         n=np.zeros(len(masks)), b=np.ones(len(masks)))
        J = np.array([np.sum((state["q"] * e ** 2)[m]) for m in masks])
        state["n"] += J <= kappa * state["floor"] * 2.0 / (2.0 - state["b"])
        state["b"] = 1.0 / (1.0 + state["n"] / c) ** decay
        b = state["b"]
        return np.full(law.n, b[0]) if len(b) == 1 else b[0] + (b[1] - b[0]) * after
    return rule


class TrueModel:
    """The law on the variant's true F_s and I_0 (model updating with a perfect fit),
    linearised along the observer's estimate or along that model's own trajectory."""
    name = "norm-optimal"

    def __init__(self, cfg, setup, along_model):
        P, pl = cfg.nominal_params, cfg.plant
        self.params = P.replace(F_s=P.F_s * pl.F_s_factor, I_0=P.I_0 + pl.I_0_offset_ma)
        self.law = norm_optimal_law(cfg, setup.reference, cfg.norm_optimal, params=self.params)
        self.along_model = along_model

    def describe(self):
        return {"name": "true-model"}

    def update(self, trial):
        x = trial.x_hat
        if self.along_model:
            from clutch_model.nominal_sim import NominalPlant
            r = NominalPlant(self.params, self.law.Ts, substeps=10).run_trial(trial.current)
            x = np.column_stack([r.piston_pos, r.spool_pos])
        return self.law.update_arrays(trial.current, trial.torque_meas, x, beta=self.law.beta_profile(trial.number))


def _robust(cfg, st, **changes):
    """robust-norm-optimal as `clutch-ilc` builds it, with [robust_norm_optimal] changes."""
    cfg = cfg.with_values("robust_norm_optimal", **changes) if changes else cfg
    return build_method(cfg, "robust-norm-optimal", shared=(st.reference, st.observer)).law


LEVERS = {
    "today": lambda cfg, st: st.law,
    "ramp-hold-300": lambda cfg, st: _law(cfg, st, beta_ramp_hold=300),
    "ramp-hold-300-wu-0.3": lambda cfg, st: _law(cfg, st, beta_ramp_hold=300, w_u=0.3),
    "ramp-hold-300-wu-0.1": lambda cfg, st: _law(cfg, st, beta_ramp_hold=300, w_u=0.1),
    "true-FsI0": lambda cfg, st: TrueModel(cfg, st, False),
    "true-FsI0-along-model": lambda cfg, st: TrueModel(cfg, st, True),
    "kesten-rms": lambda cfg, st: Stepped(_law(cfg, st), kesten(1.0)),
    "kesten-rms-c3": lambda cfg, st: Stepped(_law(cfg, st), kesten(3.0)),
    "end10-beta1": lambda cfg, st: _law(cfg, st, beta_ramp_hold=300, beta_fill_hold=300, q=NO.end_weight(400, 10, 3)),
    "end100-beta1": lambda cfg, st: _law(cfg, st, beta_ramp_hold=300, beta_fill_hold=300, q=NO.end_weight(400, 100, 3)),
    "end10-kesten-du": lambda cfg, st: Stepped(_law(cfg, st, q=NO.end_weight(400, 10, 3)), kesten(1.0, "du")),
    "end10-floor": lambda cfg, st: Stepped(_law(cfg, st, q=NO.end_weight(400, 10, 3)), noise_floor(1.5)),
    "end10-floor-phases": lambda cfg, st: Stepped(_law(cfg, st, q=NO.end_weight(400, 10, 3)),
                                                  noise_floor(1.5, per_phase=True)),
    "end10-sched-30-2": lambda cfg, st: _law(cfg, st, beta_ramp_hold=30, beta_ramp_decay=2.0,
                                             q=NO.end_weight(400, 10, 3)),
    "end10-sched-30-2-wd30": lambda cfg, st: _law(cfg, st, beta_ramp_hold=30, beta_ramp_decay=2.0, w_d=30.0,
                                                  q=NO.end_weight(400, 10, 3)),
    "end10-floor-phases-wd30": lambda cfg, st: Stepped(_law(cfg, st, w_d=30.0, q=NO.end_weight(400, 10, 3)),
                                                       noise_floor(1.5, c=2.0, decay=1.5, per_phase=True)),
    "robust-fill-hold60": lambda cfg, st: _robust(cfg, st, beta_fill_hold=60, beta_fill_decay=2.0),
    "shipped": lambda cfg, st: _robust(cfg, st),
    "robust-beta1-hold30": lambda cfg, st: _robust(cfg, st, beta0=1.0, beta_fill_hold=30, beta_ramp_hold=30),
    "robust-beta1.3-hold30": lambda cfg, st: _robust(cfg, st, beta0=1.3, beta_fill_hold=30, beta_ramp_hold=30),
    "robust-beta1.3-hold20": lambda cfg, st: _robust(cfg, st, beta0=1.3, beta_fill_hold=20, beta_ramp_hold=20),
}


def _one(args):
    run, lever = args
    cfg = run.config
    setup = build_method(cfg, "norm-optimal", shared=_shared_for(cfg, "f64"))
    law = LEVERS[lever](cfg, setup)
    res = run_learning(make_plant(cfg), setup.observer, law, setup.reference.torque,
                       setup.reference.piston_position, setup.u0, cfg.learning.iterations, snapshots=[])
    return {"variant": run.variant, "seed": run.seed, **row_metrics(res.summary())}


def stats(rows) -> dict:
    c = np.array([r["converged_max_error_nm"] for r in rows])
    t2 = np.array([301 if r["trials_to_2nm"] is None else r["trials_to_2nm"] for r in rows])
    m10 = np.array([r["max_error_at_10"] for r in rows])
    return {"converged_median": float(np.median(c)), "converged_p90": float(np.percentile(c, 90)),
            "converged_worst": float(c.max()), "never_under_2_pct": float(100 * np.mean(t2 > 300)),
            "trials_to_2nm_p90": float(np.percentile(t2, 90)), "max_error_at_10_p90": float(np.percentile(m10, 90)),
            "monotonic_pct": float(100 * np.mean([r["monotonic"] for r in rows])), "runs": len(rows)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--lever", choices=sorted(LEVERS), default="shipped")
    p.add_argument("--variants", type=int, default=20)
    p.add_argument("--seeds", default="0", help="comma-separated noise seeds (default 0)")
    p.add_argument("--spread", type=float, default=0.05)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", type=Path, help="write the configuration and rows as JSON here")
    p.add_argument("--list", action="store_true", help="list the levers and exit")
    a = p.parse_args(argv)
    if a.list:
        print("\n".join(sorted(LEVERS)))
        return 0
    seeds = tuple(int(s) for s in a.seeds.split(","))
    spec = CampaignSpec(variants=a.variants, seeds=seeds, methods=("norm-optimal",), spread=a.spread)
    runs, _ = plan_runs(spec, load_config(None))
    t0 = time.perf_counter()
    with Pool(a.workers) as pool:
        rows = pool.map(_one, [(r, a.lever) for r in runs], chunksize=1)
    st = stats(rows)
    print(f"{a.lever}: converged {st['converged_median']:.2f} / {st['converged_p90']:.2f} / "
          f"{st['converged_worst']:.2f} N m, never under 2 N m {st['never_under_2_pct']:.0f} %, trials_to_2nm p90 "
          f"{st['trials_to_2nm_p90']:.0f} (301 = never), max_error_at_10 p90 {st['max_error_at_10_p90']:.2f} N m, "
          f"monotonic {st['monotonic_pct']:.0f} %, {st['runs']} runs, {time.perf_counter() - t0:.0f} s")
    if a.out:
        a.out.write_text(json.dumps({"lever": a.lever, "variants": a.variants, "seeds": seeds, "spread": a.spread,
                                     "campaign_seed": 0, "stats": st, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
