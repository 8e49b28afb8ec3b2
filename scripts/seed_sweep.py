#!/usr/bin/env python3
"""Learning runs of one method over several noise seeds, with config overrides:
the numbers of docs/results.md's robustness and trade-off tables.

    .venv/bin/python scripts/seed_sweep.py --method norm-optimal --seeds 0-9
    .venv/bin/python scripts/seed_sweep.py --method norm-optimal --seeds 0-9 \\
        --set norm_optimal.beta_ramp_decay=1.0 --set norm_optimal.beta_min=0.05
    .venv/bin/python scripts/seed_sweep.py --method proposed --seeds 0-9 --config configs/mismatch_plus5.toml

Each run is exactly `clutch-ilc learn --method M --seed S --no-bus` with the
overrides written into the config (the direct loop; the bus run gives the same
numbers up to the DBC's quantisation), 300 trials unless --iterations.  Prints
one line per seed (SPEC §7 metrics) and a summary line; --json writes the rows.
Runs one at a time: the machines are shared.
"""
from __future__ import annotations

import argparse
import json
import sys
import tomllib
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from clutch_ilc.config.loader import load_config  # noqa: E402
from clutch_ilc.config.factory import make_plant  # noqa: E402
from clutch_ilc.learning.loop import run_learning  # noqa: E402
from clutch_ilc.learning.methods import METHODS, build_method, shared_setup  # noqa: E402


def _seeds(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out.extend(range(int(lo), int(hi or lo) + 1))
    return out


def _worst_trials(values) -> str:
    return "never" if any(v is None for v in values) else str(max(values))


def _override(cfg, assignment: str):
    key, _, value = assignment.partition("=")
    section, _, name = key.partition(".")
    if not (section and name and value):
        raise SystemExit(f"--set {assignment!r}: expected section.key=value")
    parsed = tomllib.loads(f"v = {value}")["v"]
    return cfg.with_values(section, **{name: parsed})


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--method", choices=METHODS, default="norm-optimal")
    p.add_argument("--seeds", default="0-9", help="e.g. 0-9 or 0,3,5")
    p.add_argument("--config", type=Path)
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    p.add_argument("--iterations", type=int)
    p.add_argument("--json", type=Path, help="write the rows to this file")
    args = p.parse_args(argv)
    base = load_config(args.config)
    for assignment in args.set:
        base = _override(base, assignment)
    if args.iterations:
        base = base.with_values("learning", iterations=args.iterations)
    rows = []
    shared = None
    for seed in _seeds(args.seeds):
        cfg = base.with_values("noise", seed=seed)
        if shared is None:  # the reference and the observer do not depend on the seed
            shared = shared_setup(cfg)
        setup = build_method(cfg, args.method, shared=shared)
        res = run_learning(make_plant(cfg), setup.observer, setup.law, setup.reference.torque,
                           setup.reference.piston_position, setup.u0, cfg.learning.iterations)
        s = res.summary()
        row = {k: s[k] for k in ("converged_max_error_nm", "converged_rmse_nm", "monotonic", "max_error_at_10",
                                 "trials_to_5nm", "trials_to_2nm", "input_roughness")}
        row["seed"] = seed
        rows.append(row)
        print(f"seed {seed}: converged {row['converged_max_error_nm']:.3f} N m, monotonic {row['monotonic']}, "
              f"max@10 {row['max_error_at_10']:.2f}, to 5 N m {row['trials_to_5nm']}, "
              f"to 2 N m {row['trials_to_2nm']}", flush=True)
    conv = np.array([r["converged_max_error_nm"] for r in rows])
    print(f"{args.method} {' '.join(args.set)}: monotonic {sum(r['monotonic'] for r in rows)}/{len(rows)}, "
          f"converged mean {conv.mean():.3f} worst {conv.max():.3f} N m, "
          f"max@10 worst {max(r['max_error_at_10'] for r in rows):.2f}, "
          f"to 2 N m worst {_worst_trials([r['trials_to_2nm'] for r in rows])}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
