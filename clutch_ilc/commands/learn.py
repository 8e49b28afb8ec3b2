"""`clutch-ilc learn` and `clutch-ilc compare`: the learning loop, one method
or all of them on the same seed and noise, with the paper's figures."""
from __future__ import annotations

import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

from ilc_core.errors import ConfigError, OutputError

from ..config import load_config
from ..factory import make_plant
from ..learning import run_learning
from ..methods import DEFAULT_COMPARE, METHODS, build_method, shared_setup
from ..report import plot_all, write_method_files, write_summary


def _common(p) -> None:
    p.add_argument("--iterations", type=int, metavar="N",
                   help="trials per method (default: [learning] iterations, 300)")
    p.add_argument("--seed", type=int, metavar="S", help="seed of the measurement noise, overrides [noise] seed")
    p.add_argument("--config", type=Path, metavar="FILE",
                   help="TOML file overriding any subset of the default configuration")
    p.add_argument("--kernel", choices=("f64", "q"), default="f64",
                   help="controller kernels: float64 (default) or fixed point (observer, proposed "
                        "and conventional laws; plead has no fixed-point version and stays float64)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def add_subparser(sub) -> None:
    p = sub.add_parser("learn", help="run the learning loop for one method",
                       description="Learn the solenoid-current profile trial by trial against the "
                                   "simulated clutch (in-process, no bus) and write summary.json, "
                                   "the effective config.toml, trial data and figures into --out.")
    p.add_argument("--method", choices=METHODS, default="proposed", help="learning law (default: proposed)")
    p.add_argument("--out", type=Path, default=Path("runs/learn"), metavar="DIR",
                   help="output directory (default: runs/learn)")
    _common(p)
    p.set_defaults(func=run_learn)

    c = sub.add_parser("compare", help="run all methods on the same seed and noise",
                       description="The paper's comparison: each method learns from the same initial "
                                   "input against the same plant and noise sequence; writes one report "
                                   "(summary.json, figures, per-method trial data) and prints the table.")
    c.add_argument("--methods", default=",".join(DEFAULT_COMPARE), metavar="M1,M2",
                   help=f"comma-separated methods (default: {','.join(DEFAULT_COMPARE)})")
    c.add_argument("--out", type=Path, default=Path("runs/compare"), metavar="DIR",
                   help="output directory (default: runs/compare)")
    _common(c)
    c.set_defaults(func=run_compare)


def _config(args):
    cfg = load_config(args.config)
    if args.seed is not None:
        if args.seed < 0:
            raise ConfigError(f"--seed {args.seed}: must be >= 0")
        cfg = cfg.with_values("noise", seed=args.seed)
    if args.iterations is not None:
        if args.iterations < 1:
            raise ConfigError(f"--iterations {args.iterations}: must be >= 1")
        cfg = cfg.with_values("learning", iterations=args.iterations)
    return cfg


def _prepare_out(out: Path) -> Path:
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise OutputError(f"cannot write to {out}: {exc.strerror}") from None
    return out


def _run(cfg, methods: list[str], out: Path, args) -> dict:
    results = {}
    setups = {}
    n = cfg.learning.iterations
    started = time.perf_counter()
    shared = shared_setup(cfg, kernel=args.kernel)
    for name in methods:
        setup = build_method(cfg, name, kernel=args.kernel, shared=shared)
        setups[name] = setup
        plant = make_plant(cfg)  # a fresh plant per method: the same seed, the same noise sequence
        bar = None
        if not args.quiet:
            from tqdm import tqdm
            bar = tqdm(total=n, desc=f"{name:>16}", unit="trial", leave=True, file=sys.stderr,
                       dynamic_ncols=True)

        def on_trial(i, rmse, mx, bar=bar):
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(f"max {mx:6.2f} N m, rmse {rmse:5.2f}")

        try:
            res = run_learning(plant, setup.observer, setup.law, setup.reference.torque,
                               setup.reference.piston_position, setup.u0, n,
                               on_trial=on_trial, diagnose=setup.diagnose)
        finally:
            if bar is not None:
                bar.close()
        results[name] = res
        write_method_files(out, res, setup.reference.torque, setup.reference.piston_position)
    wall = time.perf_counter() - started
    ref = next(iter(setups.values())).reference
    summary = write_summary(out, results, seed=cfg.noise.seed, sigma_w=cfg.noise.sigma_w)
    cfg.write(out / "config.toml")
    (out / "run.json").write_text(json.dumps({
        "command": sys.argv, "methods": methods, "seed": cfg.noise.seed, "iterations": n,
        "kernel": args.kernel, "wall_time_s": round(wall, 2), "python": platform.python_version(),
        "numpy": np.__version__,
    }, indent=1))
    if not args.no_plots:
        plot_all(out, results, ref.torque, ref.piston_position, float(ref.t[ref.contact_index]))
    return summary


def format_table(summary: dict) -> str:
    rows = [f"{'method':<18} {'converged max [N m]':>20} {'final RMSE [N m]':>17} {'monotonic':>10} "
            f"{'roughness [mA]':>15}"]
    for name, m in summary["methods"].items():
        rows.append(f"{name:<18} {m['converged_max_error_nm']:>20.2f} {m['converged_rmse_nm']:>17.2f} "
                    f"{str(m['monotonic']):>10} {m['input_roughness']:>15.3f}")
    return "\n".join(rows)


def run_learn(args) -> int:
    cfg = _config(args)
    out = _prepare_out(args.out)
    summary = _run(cfg, [args.method], out, args)
    print(format_table(summary))
    figs = "" if args.no_plots else " and fig_*.png"
    print(f"wrote {out}/summary.json, config.toml, run.json, {args.method}/{figs}")
    return 0


def run_compare(args) -> int:
    cfg = _config(args)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods:
        raise ConfigError(f"--methods: unknown method(s) {', '.join(unknown) or '(none)'} "
                             f"(known: {', '.join(METHODS)})")
    out = _prepare_out(args.out)
    summary = _run(cfg, methods, out, args)
    print(f"seed {summary['seed']}, {summary['iterations']} trials, sigma_w {summary['sigma_w']} N m")
    print(format_table(summary))
    figs = "" if args.no_plots else " and fig_*.png"
    print(f"wrote {out}/summary.json, config.toml, run.json, per-method folders{figs}")
    return 0
