"""`clutch-ilc learn` and `clutch-ilc compare`: the learning loop, one method
or all of them on the same seed and noise, with the paper's figures.

The trials go over CAN by default (SPEC §8): the TCU node talks to a clutch ECU
node, in this process on python-can's `virtual` interface (the embedded
default), or an ECU on the bus for any other interface (`clutch-ilc ecu`).
`--no-bus` runs the direct loop instead; the results agree up to the DBC's
quantisation."""
from __future__ import annotations

import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

from clutch_ilc.errors import ConfigError, OutputError

from clutch_ilc.config.loader import load_config
from clutch_ilc.config.factory import make_plant
from clutch_ilc.learning import checkpoint
from clutch_ilc.learning.loop import DirectTrials, RunStopped, run_learning_on
from clutch_ilc.learning.methods import DEFAULT_COMPARE, METHODS, build_method, shared_setup
from clutch_ilc.learning.report import plot_all, write_method_files, write_summary
from clutch_ilc.commands import _bus

#: how long learn/compare wait for the first ECU_Status of an ECU on the bus
ECU_WAIT_S = 5.0


def _common(p) -> None:
    p.add_argument("--iterations", type=int, metavar="N",
                   help="trials per method (default: [learning] iterations, 300)")
    p.add_argument("--seed", type=int, metavar="S", help="seed of the measurement noise, overrides [noise] seed")
    p.add_argument("--config", type=Path, metavar="FILE",
                   help="TOML file overriding any subset of the default configuration")
    p.add_argument("--kernel", choices=("f64", "q", "target"), default=None,
                   help="controller kernels: float64 (default); q = fixed point (observer, proposed, "
                        "conventional and plead; norm-optimal stays float64); target = the arithmetic "
                        "of the Cortex-M4F throughout (q, and float32 norm-optimal; docs/target.md); "
                        "--tcu sil/pil run the firmware's (q)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--resume", type=Path, metavar="DIR",
                   help="continue the run in DIR from its checkpoints (written after every trial); "
                        "refused if DIR's configuration or method differs from what is asked")
    p.add_argument("--force", action="store_true",
                   help="write into an existing, non-empty output folder (default: refuse)")
    _bus.add_bus_arguments(p)
    g = p.add_argument_group("trial path")
    g.add_argument("--no-bus", action="store_true",
                   help="direct loop: call the plant in-process, no CAN frames")
    g.add_argument("--ecu", choices=("auto", "local", "bus"), default="auto",
                   help="auto (default): start the ECU node in this process on the virtual interface, "
                        "expect one on the bus otherwise; local: start it in-process anyway; bus: "
                        "expect one on the bus")
    g.add_argument("--ecu-wait", type=float, default=ECU_WAIT_S, metavar="S",
                   help=f"seconds to wait for the ECU's first ECU_Status (default {ECU_WAIT_S:g})")
    g.add_argument("--no-bench-truth", action="store_true",
                   help="the ECU sends no ECU_BenchTruth (a HIL bench): metrics then come from the "
                        "measured, noisy torque")


def add_subparser(sub) -> None:
    p = sub.add_parser("learn", help="run the learning loop for one method",
                       description="Learn the solenoid-current profile trial by trial against the "
                                   "clutch ECU over CAN (by default an in-process ECU on python-can's "
                                   "virtual interface; --no-bus: the plant called directly) and write "
                                   "summary.json, the effective config.toml, trial data, a checkpoint "
                                   "after every trial and figures into --out.")
    p.add_argument("--method", choices=METHODS, default=None, help="learning law (default: proposed)")
    p.add_argument("--out", type=Path, default=Path("runs/learn"), metavar="DIR",
                   help="output directory (default: runs/learn)")
    p.add_argument("--tcu", choices=("python", "sil", "pil"), default="python",
                   help="which TCU learns: python (default: the TCU node of this package), sil (the C "
                        "firmware of tcu_firmware/ built for this host) or pil (the firmware built for the "
                        "Cortex-M4F, run in qemu-system-arm -M mps2-an386); sil and pil reach the "
                        "in-process ECU over SLCAN on 127.0.0.1, in lockstep, in fixed point")
    _common(p)
    p.set_defaults(func=run_learn)

    c = sub.add_parser("compare", help="run all methods on the same seed and noise",
                       description="The paper's comparison: each method learns from the same initial "
                                   "input against the same plant and noise sequence; writes one report "
                                   "(summary.json, figures, per-method trial data) and prints the table.")
    c.add_argument("--methods", default=None, metavar="M1,M2",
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


def _prepare_out(out: Path, args) -> Path:
    """The output folder: new, or refused when it holds files (unless --force or --resume)."""
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out} exists and is not a folder")
    if not args.resume and not args.force and out.is_dir() and any(out.iterdir()):
        raise OutputError(f"{out} exists and is not empty: continue its run with --resume {out}, "
                          f"or overwrite it with --force")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise OutputError(f"cannot write to {out}: {exc.strerror}") from None
    return out


def _resolve(args, asked_methods: list[str] | None) -> tuple:
    """(config, methods, out) of a new run, or of the run in --resume DIR (checked
    against anything the user asked for on this command line)."""
    if not args.resume:
        return _config(args), asked_methods, args.out
    out = args.resume
    try:
        stored_cfg = load_config(out / "config.toml")
        info = json.loads((out / "run.json").read_text())
    except (OSError, ValueError) as exc:
        raise OutputError(f"--resume {out}: no run to resume there ({' '.join(str(exc).split())})") from None
    stored_methods = list(info.get("methods", []))
    if asked_methods is not None and asked_methods != stored_methods:
        raise ConfigError(f"--resume {out}: that run learns {','.join(stored_methods)}, "
                          f"not {','.join(asked_methods)}")
    if args.config is not None or args.seed is not None or args.iterations is not None:
        asked = _config(args) if args.config is not None else stored_cfg
        if args.config is None:
            if args.seed is not None:
                asked = asked.with_values("noise", seed=args.seed)
            if args.iterations is not None:
                asked = asked.with_values("learning", iterations=args.iterations)
        diffs = checkpoint.config_differences(stored_cfg, asked)
        if diffs:
            raise ConfigError(f"--resume {out}: its configuration differs from the one asked for: "
                              + "; ".join(diffs[:4]) + (f" (+{len(diffs) - 4} more)" if len(diffs) > 4 else ""))
    return stored_cfg, stored_methods, out


class _Trials:
    """The trial path of a run: direct, or over the bus with the ECU where it is.

    Checks the bus options when made (so bad ones fail before the observer
    design), opens the bus(es) on entry (this is CLI code: the only place a
    bus is opened) and closes them on exit, whatever happened."""

    def __init__(self, cfg, args):
        self.cfg, self.args = cfg, args
        self.observer = None  # set before entering: the run's shared observer
        self.buses, self.local_ecu, self.tcu_bus, self.ecu_where = [], None, None, None
        self.bus_cfg = None
        if not args.no_bus:
            if args.ecu_wait <= 0:
                raise ConfigError(f"--ecu-wait {args.ecu_wait}: must be > 0")
            self.bus_cfg = _bus.bus_config(args)
            _bus.fault_spec(args.inject)
            _bus.check_log_path(args.log)

    def __enter__(self):
        args = self.args
        if args.no_bus:
            return self
        from can_bridge.clock import MonotonicClock

        from clutch_ilc.tcu.session import LocalEcu
        from clutch_ilc.tcu.node import BusTimeout, TcuNode
        from firmware_sim.ecu_node import EcuNode

        cfg = self.bus_cfg
        local = args.ecu == "local" or (args.ecu == "auto" and cfg["interface"] == "virtual")
        clock = MonotonicClock()
        try:
            # --inject acts on the TCU's frames only (both directions): one fault stream per run
            self.tcu_bus = tcu_bus = _bus.open_bus(cfg, args.log, inject=args.inject, clock=clock)
            self.buses.append(tcu_bus)
            if local:
                ecu_bus = _bus.open_bus(cfg)
                self.buses.append(ecu_bus)
                node = EcuNode(ecu_bus, make_plant(self.cfg), clock, realtime=args.realtime,
                               send_bench_truth=not args.no_bench_truth)
                self.local_ecu = LocalEcu(node).start()
            self.ecu_where = "in-process" if local else "on the bus"
            self._tcu = TcuNode(tcu_bus, clock, self.observer, Ts=self.cfg.trial.Ts, realtime=args.realtime,
                                expect_bench_truth=not args.no_bench_truth,
                                pump=self.local_ecu.pump if self.local_ecu else None)
            try:
                self._tcu.wait_for_ecu(args.ecu_wait)
            except BusTimeout:
                raise BusTimeout(f"no ECU_Status on {_bus.describe(cfg)} within {args.ecu_wait:g} s: "
                                 f"start an ECU with `{_bus.ecu_command(cfg, args.realtime)}` "
                                 f"(or pass --ecu local)") from None
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def source(self):
        """A trial source for one method (trial numbers start at 1: the same noise)."""
        if self.args.no_bus:
            # a fresh plant per method: the same seed, the same noise sequence
            return DirectTrials(make_plant(self.cfg), self.observer)
        from clutch_ilc.tcu.session import BusTrials

        return BusTrials(self._tcu)

    def describe(self) -> dict:
        if self.args.no_bus:
            return {"path": "direct (--no-bus)"}
        info = {"path": "bus", "interface": self.bus_cfg.get("interface"),
                "channel": str(self.bus_cfg.get("channel")), "ecu": self.ecu_where,
                "mode": "realtime" if self.args.realtime else "lockstep",
                "bench_truth": not self.args.no_bench_truth}
        if self.args.log:
            info["log"] = str(self.args.log)
        spec = getattr(self.tcu_bus, "spec", None)
        if spec is not None:  # a FaultyBus: what was injected, and how often
            info["inject"] = {"spec": str(spec), "counts": dict(self.tcu_bus.counts)}
        return info

    def __exit__(self, *exc):
        if self.local_ecu is not None:
            self.local_ecu.stop()
        for bus in self.buses:
            try:
                bus.shutdown()
            except Exception:  # closing must not hide the run's own error
                pass
        self.buses = []
        return False


def _run(cfg, methods: list[str], out: Path, args) -> dict:
    results = {}
    setups = {}
    n = cfg.learning.iterations
    started = time.perf_counter()
    trials = _Trials(cfg, args)  # checks the bus options before the observer design
    shared = shared_setup(cfg, kernel=args.kernel)
    trials.observer = shared[1]
    run_info = {"command": sys.argv, "methods": methods, "seed": cfg.noise.seed, "iterations": n,
                "kernel": args.kernel, "python": platform.python_version(), "numpy": np.__version__}
    with trials:  # the bus and the ECU first: a bad bus writes nothing
        if not args.resume:  # written before the first trial, so a killed run can be resumed
            cfg.write(out / "config.toml")
            (out / "run.json").write_text(json.dumps({**run_info, "status": "running"}, indent=1))
            for name in methods:  # --force: no stale checkpoint of an earlier run may be resumed later
                (out / name / checkpoint.NAME).unlink(missing_ok=True)
        extra, timing = _learn_all(cfg, methods, out, args, shared, trials, results, setups)
        run_info["trials"] = trials.describe()
    wall = time.perf_counter() - started
    ref = next(iter(setups.values())).reference
    summary = write_summary(out, results, seed=cfg.noise.seed, sigma_w=cfg.noise.sigma_w, extra=extra)
    (out / "run.json").write_text(json.dumps({
        **run_info, "status": "complete", "resumed": bool(args.resume), "wall_time_s": round(wall, 2),
        "bus_timing": timing,
    }, indent=1, default=str))
    if not args.no_plots:
        plot_all(out, results, ref.torque, ref.piston_position, float(ref.t[ref.contact_index]))
    return summary


def _learn_all(cfg, methods, out, args, shared, trials, results, setups) -> tuple[dict, dict]:
    """Learn every method, checkpointing after every trial; returns the extra
    entries of summary.json and the bus timing per method (for run.json; in
    real time summary.json has it too)."""
    n = cfg.learning.iterations
    bus_summary = {}
    digest = checkpoint.config_digest(cfg)
    for name in methods:
        setup = build_method(cfg, name, kernel=args.kernel, shared=shared)
        setups[name] = setup
        (out / name).mkdir(parents=True, exist_ok=True)
        ck_path = out / name / checkpoint.NAME
        meta = {"method": name, "config_sha256": digest, "seed": cfg.noise.seed, "iterations": n}
        resume = None
        if args.resume and ck_path.exists():
            res, done, u_next, _ = checkpoint.load(ck_path, {"method": name, "config_sha256": digest},
                                                   law=setup.law)
            resume = (res, done, u_next)

        def save(result, i, u, ck_path=ck_path, meta=meta, law=setup.law):
            checkpoint.save(ck_path, result, i, u, meta, law=law)

        source = trials.source()
        bar = None
        t_method = time.perf_counter()
        if not args.quiet and sys.stderr.isatty():  # no carriage-return updates in a log or CI
            from tqdm import tqdm
            bar = tqdm(total=n, initial=resume[1] if resume else 0, desc=f"{name:>16}", unit="trial",
                       leave=True, file=sys.stderr, dynamic_ncols=True)

        def on_trial(i, rmse, mx, bar=bar):
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(f"max {mx:6.2f} N m, rmse {rmse:5.2f}")

        try:
            res = run_learning_on(source, setup.law, setup.reference.torque,
                                  setup.reference.piston_position, setup.u0, n, on_trial=on_trial,
                                  diagnose=setup.diagnose,
                                  metrics_from="measured" if args.no_bench_truth and not args.no_bus
                                  else "bench", checkpoint=save, resume=resume)
        except RunStopped as exc:
            where = f"continue with --resume {out}" if ck_path.exists() else "no trial was completed"
            raise RunStopped(f"{exc}; checkpoint {ck_path if ck_path.exists() else '(none)'}: {where}") from None
        finally:
            if bar is not None:
                bar.close()
        results[name] = res
        if not args.quiet and bar is None:
            print(f"{name}: {n} trials in {time.perf_counter() - t_method:.1f} s, last max error "
                  f"{res.max_error_nm[-1]:.2f} N m", file=sys.stderr, flush=True)
        write_method_files(out, res, setup.reference.torque, setup.reference.piston_position)
        if hasattr(source, "timing"):
            bus_summary[name] = source.timing()
    extra = {"trial_path": trials.describe(), "tcu": {"kind": "python", "kernel": args.kernel}}
    if bus_summary and args.realtime:  # lockstep timing is the machine's, not the run's: run.json only
        extra["bus_timing"] = bus_summary
    if args.no_bench_truth and not args.no_bus:
        extra["metrics_from"] = "measured torque (no bench truth): not comparable to SPEC §7"
    return extra, bus_summary


def _print_bus(summary: dict) -> None:
    """The trial path, and in real time the tick-period jitter and deadline misses."""
    path = summary.get("trial_path", {})
    if path.get("path") != "bus":
        return
    print(f"bus: {path['interface']}:{path['channel']}, ECU {path['ecu']}, {path['mode']}"
          + ("" if path.get("bench_truth", True) else ", no bench truth: metrics from the measured torque"))
    if path.get("mode") != "realtime":
        return
    for name, t in summary.get("bus_timing", {}).items():
        j = t["period_jitter_ms"]
        misses = "n/a" if t["deadline_misses"] is None else t["deadline_misses"]
        print(f"  {name}: period jitter median {j['median']:.3f} ms, p99 {j['p99']:.3f} ms, max {j['max']:.3f} ms; "
              f"deadline misses {misses}; missing samples {t['missing_samples']} ({t['trials']} trials)")


def _opt(value, fmt: str) -> str:
    """A metric that may be missing (None: never reached, or the run is too short) as '-'."""
    return "-" if value is None else format(value, fmt)


def format_table(summary: dict) -> str:
    rows = [f"{'method':<18} {'converged max [N m]':>20} {'final RMSE [N m]':>17} {'monotonic':>10} "
            f"{'max @10 [N m]':>14} {'to 5 N m':>9} {'to 2 N m':>9} {'roughness [mA]':>15}"]
    for name, m in summary["methods"].items():
        rows.append(f"{name:<18} {m['converged_max_error_nm']:>20.2f} {m['converged_rmse_nm']:>17.2f} "
                    f"{str(m['monotonic']):>10} {_opt(m.get('max_error_at_10'), '.2f'):>14} "
                    f"{_opt(m.get('trials_to_5nm'), 'd'):>9} {_opt(m.get('trials_to_2nm'), 'd'):>9} "
                    f"{m['input_roughness']:>15.3f}")
    return "\n".join(rows)


def run_learn(args) -> int:
    if args.tcu != "python":
        from clutch_ilc.commands import _firmware
        _firmware.check_args(args)
    cfg, methods, out = _resolve(args, [args.method] if args.method else None)
    methods = methods or ["proposed"]
    if len(methods) != 1:
        raise ConfigError(f"--resume {out}: that is a compare run of {','.join(methods)}; resume it with compare")
    out = _prepare_out(out, args)
    if args.tcu != "python":
        summary = _firmware.run_firmware_learn(args, cfg, methods, out)
        print(format_table(summary))
        t = summary["tcu"]
        print(f"tcu: {t['kind']} on {t['on']}; {t['lockstep_ticks_per_s']} ticks/s; ECU bad frames "
              f"{t['ecu']['bad_frames']}" + (f"; {t['instructions_per_tick']} instructions per tick"
                                             if "instructions_per_tick" in t else ""))
        print(f"wrote {out}/summary.json, config.toml, run.json, {methods[0]}/")
        return 0
    args.kernel = args.kernel or "f64"
    summary = _run(cfg, methods, out, args)
    print(format_table(summary))
    _print_bus(summary)
    figs = "" if args.no_plots else " and fig_*.png"
    print(f"wrote {out}/summary.json, config.toml, run.json, {methods[0]}/{figs}")
    return 0


def run_compare(args) -> int:
    asked = None
    if args.methods is not None:
        asked = [m.strip() for m in args.methods.split(",") if m.strip()]
        unknown = [m for m in asked if m not in METHODS]
        if unknown or not asked:
            raise ConfigError(f"--methods: unknown method(s) {', '.join(unknown) or '(none)'} "
                              f"(known: {', '.join(METHODS)})")
    args.kernel = args.kernel or "f64"
    cfg, methods, out = _resolve(args, asked)
    methods = methods or list(DEFAULT_COMPARE)
    out = _prepare_out(out, args)
    summary = _run(cfg, methods, out, args)
    print(f"seed {summary['seed']}, {summary['iterations']} trials, sigma_w {summary['sigma_w']} N m")
    print(format_table(summary))
    _print_bus(summary)
    figs = "" if args.no_plots else " and fig_*.png"
    print(f"wrote {out}/summary.json, config.toml, run.json, per-method folders{figs}")
    return 0
