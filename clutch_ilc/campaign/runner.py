"""Robustness campaigns (SPEC §9, issue 10): many plant variants x noise
seeds x methods, each one learning run of SPEC §7, executed on Dask.

A campaign is planned (`plan_runs`) into `RunSpec`s, one per (variant j,
noise seed, method); each carries the run's whole effective `Config` (the
variant's [plant] factors, [noise] seed, [learning] iterations), so a worker
needs nothing else and the row it returns can be repeated alone with
`clutch-ilc learn --config <out>/variants/vJJJJ.toml --seed S --method M`.

Execution (`execute_runs`) goes to a `dask.distributed` client (a
`LocalCluster` of worker processes on 127.0.0.1 by default, or an existing
scheduler) or, with `workers=0`, runs serially in this process.  Every
finished run is appended at once as one JSON line to `runs.jsonl` in the
output folder, the journal: a campaign killed at any point resumes from it,
skipping the runs whose key (variant, seed, method, config hash) it holds.

Output folder (`run_campaign`):

    campaign.json        the campaign's settings, counts, wall time and the per-method summary
    config.toml          the base configuration (before the variant draw)
    variants/vJJJJ.toml  the effective configuration of variant j (rerun a row with `learn`)
    runs.jsonl           the journal, one row per finished run (with its per-trial errors)
    runs.parquet         one row per run, with the per-trial max error and RMSE as list columns
    runs.csv             the same rows without the per-trial lists
    fig_campaign_converged.png   distribution of the converged max error per method
    fig_campaign_band.png        max error vs trial: median and 10-90 % band per method
"""
from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import logging
import os
import platform
import threading
import time
from collections import OrderedDict
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Iterator, Sequence

import numpy as np

from firmware_sim.settings import VARIANT_FACTORS, plant_variant
from clutch_ilc.errors import ClutchIlcError, ConfigError, OutputError

from clutch_ilc.config.loader import Config
from clutch_ilc.config.factory import make_plant
from clutch_ilc.learning.loop import run_learning
from clutch_ilc.learning.methods import METHODS, build_method, shared_setup

log = logging.getLogger(__name__)

#: bump when the meaning of a row changes, so old journal rows are not reused
ROW_VERSION = 1
#: the [plant] keys a variant draws (SPEC §9), as they appear in every row
PLANT_KEYS = (*VARIANT_FACTORS, "I_0_offset_ma")
#: the trial-efficiency metrics of SPEC §7 that count trials (None: never got there)
TRIALS_TO = ("trials_to_5nm", "trials_to_2nm")
#: a run counts as converged in the summary when its converged max error is below this [N m]
CONVERGED_NM = 2.0
JOURNAL = "runs.jsonl"


class SchedulerError(ClutchIlcError, ConnectionError):
    """The Dask scheduler cannot be reached, or has no workers."""


# ---------------------------------------------------------------- planning

@dataclass(frozen=True)
class CampaignSpec:
    """What a campaign runs: variants 0..variants-1 of SPEC §9 (spread,
    campaign_seed), each with every noise seed and every method."""

    variants: int
    seeds: tuple[int, ...]
    methods: tuple[str, ...]
    spread: float = 0.05
    campaign_seed: int = 0
    iterations: int = 300
    kernel: str = "f64"

    def validate(self) -> None:
        if isinstance(self.variants, bool) or not isinstance(self.variants, int) or self.variants < 1:
            raise ConfigError(f"--variants {self.variants!r}: must be an integer >= 1")
        if not self.seeds:
            raise ConfigError("--seeds: no seed given")
        bad = [s for s in self.seeds if isinstance(s, bool) or not isinstance(s, int) or s < 0]
        if bad:
            raise ConfigError(f"--seeds: {bad[0]!r} is not an integer >= 0")
        if len(set(self.seeds)) != len(self.seeds):
            raise ConfigError("--seeds: a seed is listed twice")
        if not self.methods:
            raise ConfigError("--methods: no method given")
        unknown = [m for m in self.methods if m not in METHODS]
        if unknown:
            raise ConfigError(f"--methods: unknown method(s) {', '.join(unknown)} (known: {', '.join(METHODS)})")
        if len(set(self.methods)) != len(self.methods):
            raise ConfigError("--methods: a method is listed twice")
        if isinstance(self.iterations, bool) or not isinstance(self.iterations, int) or self.iterations < 1:
            raise ConfigError(f"--iterations {self.iterations!r}: must be an integer >= 1")
        if self.kernel not in ("f64", "q"):
            raise ConfigError(f"--kernel {self.kernel!r}: must be 'f64' or 'q'")
        if isinstance(self.campaign_seed, bool) or not isinstance(self.campaign_seed, int) \
                or self.campaign_seed < 0:
            raise ConfigError(f"--campaign-seed {self.campaign_seed!r}: must be an integer >= 0")
        if isinstance(self.spread, bool) or not isinstance(self.spread, (int, float)) \
                or not 0.0 <= self.spread < 1.0:
            raise ConfigError(f"--spread {self.spread!r}: must lie in [0, 1)")

    @property
    def n_runs(self) -> int:
        return self.variants * len(self.seeds) * len(self.methods)


@dataclass(frozen=True)
class RunSpec:
    """One learning run: plant variant `variant` of the campaign, noise seed
    `seed`, learning law `method`; `config` is its whole effective
    configuration (variant [plant], [noise] seed, [learning] iterations)."""

    variant: int
    seed: int
    method: str
    kernel: str
    campaign_seed: int
    spread: float
    config: Config
    config_hash: str
    config_file: str  # the variant's TOML, relative to the output folder

    @property
    def key(self) -> tuple:
        return run_key(self.variant, self.seed, self.method, self.config_hash)

    @property
    def label(self) -> str:
        return f"variant {self.variant} seed {self.seed} {self.method}"

    def base_row(self) -> dict:
        plant = self.config.plant
        return {"variant": self.variant, "seed": self.seed, "method": self.method, "kernel": self.kernel,
                "campaign_seed": self.campaign_seed, "spread": self.spread,
                "iterations": self.config.learning.iterations,
                **{k: getattr(plant, k) for k in PLANT_KEYS},
                "config_hash": self.config_hash, "config_file": self.config_file}


def run_key(variant: int, seed: int, method: str, config_hash: str) -> tuple:
    """The identity of a run in the journal: a re-run skips a key it holds."""
    return (int(variant), int(seed), str(method), str(config_hash))


def law_section(method: str, sections: Iterable[str]) -> str | None:
    """The config section of a method's settings: its name with "_" for "-"
    ([norm_optimal]), else the part before the first "-" ([proposed] for
    proposed-literal); None if there is none."""
    sections = set(sections)
    for name in (method.replace("-", "_"), method.split("-", 1)[0]):
        if name in sections:
            return name
    return None


def config_hash(cfg: Config, kernel: str, method: str) -> str:
    """Hash of what determines the numbers of a `method` run: the effective
    configuration (floats by repr) without the sections of the *other*
    methods (so tuning plead, or a new method's section, leaves the proposed
    rows valid), the kernel and ROW_VERSION.  Any other section counts, also
    one added later: a resume then recomputes rather than mixes."""
    raw = cfg.to_dict()
    own = law_section(method, raw)
    for m in METHODS:
        other = law_section(m, raw)
        if other is not None and other != own:
            raw.pop(other, None)
    text = json.dumps({"config": raw, "kernel": kernel, "method": method, "row_version": ROW_VERSION},
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def variant_config(base: Config, spec: CampaignSpec, variant: int) -> Config:
    """The effective configuration of plant variant `variant`: `base` with
    the SPEC §9 draw in [plant] and the campaign's iterations."""
    plant = plant_variant(base.plant, spread=float(spec.spread), campaign_seed=spec.campaign_seed,
                          variant=variant, I_0_nominal=base.nominal_params.I_0)
    return (base.with_values("plant", **{k: getattr(plant, k) for k in PLANT_KEYS})
                .with_values("learning", iterations=spec.iterations))


def variant_file(variant: int) -> str:
    return f"variants/v{variant:04d}.toml"


def plan_runs(spec: CampaignSpec, base: Config) -> tuple[list[RunSpec], dict[int, Config]]:
    """All runs of the campaign, ordered by variant, seed, method, and the
    effective configuration of each variant (noise seed as in `base`)."""
    spec.validate()
    runs, variants = [], {}
    for j in range(spec.variants):
        vcfg = variant_config(base, spec, j)
        variants[j] = vcfg
        for seed in spec.seeds:
            cfg = vcfg.with_values("noise", seed=seed)
            for method in spec.methods:
                runs.append(RunSpec(variant=j, seed=seed, method=method, kernel=spec.kernel,
                                    campaign_seed=spec.campaign_seed, spread=float(spec.spread), config=cfg,
                                    config_hash=config_hash(cfg, spec.kernel, method),
                                    config_file=variant_file(j)))
    return runs, variants


# ------------------------------------------------------------- one run

def row_metrics(summary: dict) -> dict:
    """The per-run numbers of a row from `LearningResult.summary()` (SPEC §7,
    computed by clutch_ilc.learning.metrics), plus the per-trial max error and RMSE."""
    mx = [float(v) for v in summary["max_error_nm"]]
    row = {
        "initial_max_error_nm": mx[0],
        "converged_max_error_nm": float(summary["converged_max_error_nm"]),
        "converged_rmse_nm": float(summary["converged_rmse_nm"]),
        "monotonic": bool(summary["monotonic"]),
        "input_roughness": float(summary["input_roughness"]),
    }
    for k in (*TRIALS_TO, "max_error_at_10"):
        v = summary[k]
        row[k] = None if v is None else (int(v) if k in TRIALS_TO else float(v))
    row["max_error_nm_per_trial"] = mx
    row["rmse_nm_per_trial"] = [float(v) for v in summary["rmse_nm"]]
    return row


# The reference and observer depend on the controller's configuration only,
# never on [plant] or the noise seed: one per worker thread serves every
# variant.  Per thread, because `Observer.run` keeps its state in the object.
_SHARED = threading.local()
_SHARED_MAX = 4


def _shared_for(cfg: Config, kernel: str):
    raw = cfg.to_dict()
    raw.pop("plant")
    raw["noise"].pop("seed")
    raw["learning"].pop("iterations")
    key = hashlib.sha256(json.dumps([raw, kernel], sort_keys=True).encode()).hexdigest()
    cache = getattr(_SHARED, "cache", None)
    if cache is None:
        cache = _SHARED.cache = OrderedDict()
    if key not in cache:
        cache[key] = shared_setup(cfg, kernel=kernel)
        while len(cache) > _SHARED_MAX:
            cache.popitem(last=False)
    cache.move_to_end(key)
    return cache[key]


def run_one(run: RunSpec) -> dict:
    """Execute one learning run (the direct loop of `clutch-ilc learn`) and
    return its row.  Any exception is recorded in the row (status "failed",
    error "Type: message"), not raised: one bad plant must not stop a campaign."""
    started = time.perf_counter()
    row = run.base_row()
    try:
        cfg = run.config
        setup = build_method(cfg, run.method, kernel=run.kernel, shared=_shared_for(cfg, run.kernel))
        # no diagnose: the per-trial rho of the proposed law is not part of a row
        result = run_learning(make_plant(cfg), setup.observer, setup.law, setup.reference.torque,
                              setup.reference.piston_position, setup.u0, cfg.learning.iterations,
                              snapshots=[])
        row.update(row_metrics(result.summary()))
        row.update(status="ok", error=None)
    except Exception as exc:  # noqa: BLE001 - a failed run is a result of the campaign
        log.info("%s failed: %s: %s", run.label, type(exc).__name__, exc)
        row.update(status="failed", error=f"{type(exc).__name__}: {exc}")
    row["wall_time_s"] = time.perf_counter() - started
    return row


def failed_row(run: RunSpec, error: str) -> dict:
    """The row of a run lost outside `run_one` (a worker that died)."""
    return {**run.base_row(), "status": "failed", "error": error, "wall_time_s": None}


# ----------------------------------------------------------------- journal

class Journal:
    """Append-only JSON-lines store of finished runs (`runs.jsonl`).

    Each row is written and flushed to disk as soon as its run finishes, so
    a kill loses at most the runs in flight.  A torn last line (killed while
    writing) is cut off when the journal is opened again."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.rows: dict[tuple, dict] = {}
        self._load()
        self._fh = None

    def _load(self) -> None:
        if not self.path.exists():
            return
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            cut = data.rfind(b"\n") + 1
            log.warning("%s: dropping a torn last line (%d bytes) of an interrupted campaign",
                        self.path, len(data) - cut)
            with open(self.path, "r+b") as fh:
                fh.truncate(cut)
            data = data[:cut]
        for n, line in enumerate(data.decode().splitlines(), start=1):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
                key = run_key(row["variant"], row["seed"], row["method"], row["config_hash"])
            except (ValueError, KeyError, TypeError):
                log.warning("%s:%d: not a campaign row, ignored", self.path, n)
                continue
            self.rows[key] = row  # a later line (a retried run) replaces an earlier one

    def append(self, row: dict) -> None:
        if self._fh is None:
            try:
                self._fh = open(self.path, "a")
            except OSError as exc:
                raise OutputError(f"cannot write {self.path}: {exc.strerror}") from None
        self._fh.write(json.dumps(row) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self.rows[run_key(row["variant"], row["seed"], row["method"], row["config_hash"])] = row

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


# --------------------------------------------------------------- executing

@dataclass
class Progress:
    """Counts of a campaign in progress, handed to the `on_progress` callback
    after every finished run (and once at the start, with `row` None)."""

    total: int
    skipped: int = 0
    done: int = 0
    failed: int = 0
    running: int = 0
    row: dict | None = None

    @property
    def finished(self) -> int:
        return self.skipped + self.done


ProgressFn = Callable[[Progress], None]


@contextmanager
def _dask_logs_quiet() -> Iterator[None]:
    """Dask logs every connect and close at INFO on its own handler; keep
    that out of a campaign's output unless the root logger asks for DEBUG."""
    import distributed  # noqa: F401 - importing it sets its loggers' levels: adjust after

    dlog = logging.getLogger("distributed")
    before = dlog.level
    if logging.getLogger().getEffectiveLevel() > logging.DEBUG:
        dlog.setLevel(max(before, logging.WARNING))
    try:
        yield
    finally:
        dlog.setLevel(before)


@contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None,
                connect_timeout: float = 20.0) -> Iterator:
    """A `distributed.Client`: on the scheduler at `scheduler`
    (e.g. "tcp://HOST:8786"), or on a new `LocalCluster` of `workers` worker
    processes (default: the core count), one thread each, on 127.0.0.1 with
    no dashboard.  Raises SchedulerError if the scheduler cannot be reached,
    or shows no worker, within `connect_timeout` seconds."""
    with _dask_logs_quiet():
        with _dask_client(scheduler, workers, connect_timeout) as client:
            yield client


@contextmanager
def _dask_client(scheduler: str | None, workers: int | None, connect_timeout: float) -> Iterator:
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout=connect_timeout, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise SchedulerError(f"cannot reach the Dask scheduler at {scheduler} within "
                                 f"{connect_timeout:g} s ({type(exc).__name__}: {exc})") from None
        try:
            try:
                client.wait_for_workers(1, timeout=connect_timeout)
            except (OSError, TimeoutError):
                raise SchedulerError(f"the Dask scheduler at {scheduler} has no worker after "
                                     f"{connect_timeout:g} s; start one with `dask worker {scheduler}`") from None
            yield client
        finally:
            client.close()
        return
    n = (os.cpu_count() or 1) if workers is None else workers
    if n < 1:
        raise ConfigError(f"--workers {n}: must be >= 1 for a local cluster (0 runs serially)")
    # no dashboard; the scheduler's plain HTTP endpoint (health, metrics) on
    # a free loopback port, so campaigns of several users do not fight over 8787
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=None, worker_dashboard_address=None,
                           scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                           silence_logs=logging.ERROR)
    try:
        client = Client(cluster, set_as_default=False)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def _serial(runs: Sequence[RunSpec]) -> Iterator[tuple[RunSpec, dict]]:
    for run in runs:
        yield run, run_one(run)


def _on_dask(client, runs: Sequence[RunSpec], tick: Callable[[int], None]) -> Iterator[tuple[RunSpec, dict]]:
    """Yield (run, row) as runs finish on `client`, keeping about two runs
    per worker thread in flight (so a campaign of any size costs the
    scheduler little, and an interrupt cancels little)."""
    from distributed import as_completed

    todo = list(reversed(runs))
    by_future = {}
    done_set = as_completed(loop=client.loop)

    def threads() -> int:
        return max(1, sum(client.nthreads().values()))

    def fill() -> None:
        while todo and len(by_future) < 2 * threads() + 1:
            run = todo.pop()
            fut = client.submit(run_one, run, pure=False,
                                key=f"clutch-ilc-run-v{run.variant}-s{run.seed}-{run.method}-{run.config_hash}-"
                                    f"{os.urandom(4).hex()}")
            by_future[fut] = run
            done_set.add(fut)

    fill()
    tick(min(len(by_future), threads()))
    try:
        for fut in done_set:
            run = by_future.pop(fut)
            if fut.status == "finished":
                row = fut.result()
            elif fut.status == "cancelled":  # the scheduler went away: nothing is known of the run
                raise SchedulerError("lost the Dask scheduler with runs in flight; the finished runs "
                                     "are kept, rerun the same command to resume")
            else:  # the run's workers died under it (distributed.KilledWorker): recorded as failed
                try:
                    exc = fut.exception()
                    row = failed_row(run, f"{type(exc).__name__}: {exc}")
                except Exception as lost:  # noqa: BLE001
                    raise SchedulerError(f"lost a run on the Dask cluster ({type(lost).__name__}: {lost}); "
                                         f"rerun the same command to resume") from None
            fut.release()
            fill()
            tick(min(len(by_future), threads()))
            yield run, row
    finally:
        if by_future:
            client.cancel(list(by_future))


def execute_runs(runs: Sequence[RunSpec], journal: Journal, *, client=None,
                 on_progress: ProgressFn | None = None, skipped: int = 0) -> list[dict]:
    """Run `runs` (on `client`, or serially in this process when it is
    None), appending each row to `journal` as it finishes; returns the new rows."""
    progress = Progress(total=len(runs) + skipped, skipped=skipped)

    def tick(running: int) -> None:
        progress.running = running

    if on_progress is not None:
        progress.running = 0 if client is None else min(len(runs), max(1, sum(client.nthreads().values())))
        on_progress(progress)
    rows = []
    source = _serial(runs) if client is None else _on_dask(client, runs, tick)
    for _run, row in source:
        journal.append(row)
        rows.append(row)
        progress.done += 1
        progress.failed += row["status"] != "ok"
        if client is None:
            progress.running = 1 if progress.done < len(runs) else 0
        progress.row = row
        if on_progress is not None:
            on_progress(progress)
    return rows


# ----------------------------------------------------------------- summary

def _quantile(values: list[float], q: float, method: str = "linear") -> float | None:
    if not values:
        return None
    v = float(np.quantile(np.asarray(values, dtype=float), q, method=method))
    return None if not np.isfinite(v) else v


def summarize(rows: Iterable[dict], methods: Sequence[str]) -> dict:
    """Per method: runs, failed, converged max error (median, p90, worst),
    share monotonic, share converged under 2 N m, trials to 5 / 2 N m
    (median, p90, worst; `never` counts the runs that do not get there, and
    a quantile that falls on them is None) and median MAX_10.  Shares are
    over all runs of the method, a failed run counting as neither."""
    rows = list(rows)
    out = {}
    for m in methods:
        mine = [r for r in rows if r["method"] == m]
        ok = [r for r in mine if r["status"] == "ok"]
        n = len(mine)
        conv = [r["converged_max_error_nm"] for r in ok]
        s = {
            "runs": n,
            "failed": n - len(ok),
            "converged_max_error_nm": {"median": _quantile(conv, 0.5), "p90": _quantile(conv, 0.9),
                                       "worst": max(conv) if conv else None},
            "share_monotonic": sum(r["monotonic"] for r in ok) / n if n else None,
            "share_converged_under_2nm": sum(c < CONVERGED_NM for c in conv) / n if n else None,
            "max_error_at_10_median": _quantile([r["max_error_at_10"] for r in ok
                                                 if r["max_error_at_10"] is not None], 0.5),
        }
        for k in TRIALS_TO:
            t = [np.inf if r[k] is None else r[k] for r in ok]
            q = {name: _quantile(t, p, "inverted_cdf") for name, p in (("median", 0.5), ("p90", 0.9))}
            s[k] = {**{name: None if v is None else int(v) for name, v in q.items()},
                    "worst": (None if not t or not np.isfinite(max(t)) else int(max(t))),
                    "never": int(sum(bool(np.isinf(x)) for x in t))}
        out[m] = s
    return out


def format_summary(summary: dict) -> str:
    """The per-method summary as a text table (N m; trials)."""
    def f(v, fmt="{:.2f}"):
        return "-" if v is None else fmt.format(v)

    head = (f"{'method':<18}{'runs':>6}{'failed':>7}{'median':>9}{'p90':>9}{'worst':>9}{'monotonic':>10}"
            f"{'< 2 N m':>9}{'to 2 N m med/worst':>20}")
    lines = [f"{'':<40}converged max error [N m]", head]
    for m, s in summary.items():
        c, t2 = s["converged_max_error_nm"], s["trials_to_2nm"]
        worst2 = "never" if t2["never"] else f(t2["worst"], "{:d}")
        lines.append(f"{m:<18}{s['runs']:>6}{s['failed']:>7}{f(c['median']):>9}{f(c['p90']):>9}"
                     f"{f(c['worst']):>9}{f(s['share_monotonic'], '{:.0%}'):>10}"
                     f"{f(s['share_converged_under_2nm'], '{:.0%}'):>9}"
                     f"{f(t2['median'], '{:d}') + ' / ' + worst2:>20}")
    return "\n".join(lines)


# ------------------------------------------------------------ result files

SCALAR_COLUMNS = ("variant", "seed", "method", "kernel", "campaign_seed", "spread", "iterations",
                  *PLANT_KEYS, "status", "error", "initial_max_error_nm", "converged_max_error_nm",
                  "converged_rmse_nm", "monotonic", "trials_to_5nm", "trials_to_2nm", "max_error_at_10",
                  "input_roughness", "wall_time_s", "config_hash", "config_file")
TRACE_COLUMNS = ("max_error_nm_per_trial", "rmse_nm_per_trial")


def _schema():
    import pyarrow as pa

    types = {"variant": pa.int32(), "seed": pa.int64(), "campaign_seed": pa.int64(), "iterations": pa.int32(),
             "trials_to_5nm": pa.int32(), "trials_to_2nm": pa.int32(), "monotonic": pa.bool_(),
             **{k: pa.string() for k in ("method", "kernel", "status", "error", "config_hash", "config_file")}}
    fields = [pa.field(c, types.get(c, pa.float64())) for c in SCALAR_COLUMNS]
    fields += [pa.field(c, pa.list_(pa.float64())) for c in TRACE_COLUMNS]
    return pa.schema(fields)


def write_tables(out: Path, rows: Sequence[dict]) -> None:
    """runs.parquet (every column, per-trial lists included) and runs.csv (scalars)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = (*SCALAR_COLUMNS, *TRACE_COLUMNS)
    table = pa.Table.from_pylist([{c: r.get(c) for c in cols} for r in rows], schema=_schema())
    pq.write_table(table, out / "runs.parquet")
    with open(out / "runs.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(SCALAR_COLUMNS)
        for r in rows:
            w.writerow(["" if r.get(c) is None else (repr(r[c]) if isinstance(r[c], float) else r[c])
                        for c in SCALAR_COLUMNS])


def read_rows(out: Path) -> list[dict]:
    """The rows of `out`/runs.parquet as dicts (None for nulls)."""
    import pyarrow.parquet as pq

    return pq.read_table(Path(out) / "runs.parquet").to_pylist()


def plot_campaign(out: Path, rows: Sequence[dict], methods: Sequence[str]) -> list[str]:
    """fig_campaign_converged.png (empirical distribution of the converged
    max error per method, log scale) and fig_campaign_band.png (max error vs
    trial: median line and 10-90 % band per method)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from clutch_ilc.learning.report import METHOD_STYLE

    ok = [r for r in rows if r["status"] == "ok"]
    names = []
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for k, m in enumerate(methods):
        v = np.sort([r["converged_max_error_nm"] for r in ok if r["method"] == m])
        if v.size:
            ax.step(v, np.arange(1, v.size + 1) / v.size, where="post", color=METHOD_STYLE.get(m, f"C{k}"),
                    label=f"{m} (n={v.size})")
    ax.axvline(CONVERGED_NM, color="0.5", ls=":", lw=1)
    ax.set_xscale("log")
    ax.set_xlabel("converged max error [N m] (mean of the last 10 trials)")
    ax.set_ylabel("share of runs <= x")
    ax.set_title("Robustness campaign: converged max error per method")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(out / "fig_campaign_converged.png", dpi=120)
    plt.close(fig)
    names.append("fig_campaign_converged.png")

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for k, m in enumerate(methods):
        traces = [r["max_error_nm_per_trial"] for r in ok if r["method"] == m]
        if not traces:
            continue
        n = min(len(t) for t in traces)
        a = np.array([t[:n] for t in traces])
        trial = np.arange(1, n + 1)
        lo, med, hi = np.quantile(a, [0.1, 0.5, 0.9], axis=0)
        c = METHOD_STYLE.get(m, f"C{k}")
        ax.fill_between(trial, lo, hi, color=c, alpha=0.2, lw=0)
        ax.plot(trial, med, color=c, lw=1.5, label=m)
    ax.set_yscale("log")
    ax.set_xlabel("trial")
    ax.set_ylabel("max |error| [N m]")
    ax.set_title("Max error per trial: median and 10-90 % of the runs")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "fig_campaign_band.png", dpi=120)
    plt.close(fig)
    names.append("fig_campaign_band.png")
    return names


# ---------------------------------------------------------------- campaign

@dataclass
class CampaignResult:
    out: Path
    rows: list[dict]          # one per run of the campaign, in plan order
    summary: dict             # per method, see `summarize`
    computed: int             # runs executed now
    skipped: int              # runs taken from the journal
    wall_time_s: float


def check_scheduler_address(address: str) -> None:
    """Refuse an address that names no host and port, before any connection attempt."""
    from distributed.comm import get_address_host_port

    try:
        get_address_host_port(address)
    except ValueError as exc:
        raise ConfigError(f"--scheduler {address!r}: not a scheduler address like tcp://HOST:8786 "
                          f"({exc})") from None


@contextmanager
def _exclusive(out: Path) -> Iterator[None]:
    """Hold `out`/.campaign.lock: two campaigns must not write one folder."""
    import fcntl

    with open(out / ".campaign.lock", "w") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise OutputError(f"{out}: another campaign is writing this folder (it holds "
                              f"{out / '.campaign.lock'})") from None
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def prepare_out(out: Path) -> Path:
    out = Path(out)
    try:
        (out / "variants").mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise OutputError(f"cannot write to {out}: {exc.strerror}") from None
    return out


def run_campaign(spec: CampaignSpec, base: Config, out: Path, *, scheduler: str | None = None,
                 workers: int | None = None, connect_timeout: float = 20.0, retry_failed: bool = False,
                 plots: bool = True, on_progress: ProgressFn | None = None,
                 command: Sequence[str] | None = None, rerun: str | None = None) -> CampaignResult:
    """Plan, execute (resuming from `out`/runs.jsonl) and report a campaign.

    workers=0 runs serially in this process (no Dask); otherwise the runs go
    to the scheduler at `scheduler` or to a LocalCluster of `workers`
    processes.  Failed runs in the journal are skipped like finished ones
    unless `retry_failed`.  `command` and `rerun` (how to repeat a row) go
    into campaign.json as given.  On an interrupt the rows finished so far are
    written out before the KeyboardInterrupt propagates."""
    started = time.perf_counter()
    runs, variants = plan_runs(spec, base)
    if scheduler is not None:
        check_scheduler_address(scheduler)
    out = Path(out)

    def pending(journal: Journal) -> list[RunSpec]:
        def finished(run: RunSpec) -> bool:
            row = journal.rows.get(run.key)
            return row is not None and (row["status"] == "ok" or not retry_failed)
        return [r for r in runs if not finished(r)]

    info = {"executor": "serial" if workers == 0 else (scheduler or "LocalCluster")}
    interrupted = False
    with ExitStack() as stack:
        client = None
        # connect before writing anything (a bad address leaves no files), and
        # only if there is something to run
        if pending(Journal(out / JOURNAL)) and workers != 0:
            client = stack.enter_context(dask_client(scheduler, workers, connect_timeout))
            info["workers"] = len(client.nthreads())
            info["threads"] = sum(client.nthreads().values())
        prepare_out(out)
        stack.enter_context(_exclusive(out))
        journal = Journal(out / JOURNAL)  # again, under the lock
        todo = pending(journal)
        skipped = len(runs) - len(todo)
        if skipped:
            log.info("%s: %d of %d runs already finished, skipped", out, skipped, len(runs))
        base.write(out / "config.toml")
        for j, vcfg in variants.items():
            (out / variant_file(j)).write_text(vcfg.to_toml())
        try:
            if not todo:
                if on_progress is not None:
                    on_progress(Progress(total=len(runs), skipped=skipped))
            else:
                execute_runs(todo, journal, client=client, on_progress=on_progress, skipped=skipped)
        except KeyboardInterrupt:
            interrupted = True
            raise
        finally:
            journal.close()
            rows = [journal.rows[r.key] for r in runs if r.key in journal.rows]
            if rows:
                _write_reports(out, spec, rows, runs, skipped, started, info, plots and not interrupted,
                               command, rerun)
    wall = time.perf_counter() - started
    summary = summarize(rows, spec.methods)
    return CampaignResult(out=out, rows=rows, summary=summary, computed=len(rows) - skipped,
                          skipped=skipped, wall_time_s=wall)


def _write_reports(out, spec, rows, runs, skipped, started, info, plots, command, rerun) -> None:
    write_tables(out, rows)
    summary = summarize(rows, spec.methods)
    doc = {
        "campaign": dataclasses.asdict(spec),
        "runs_planned": len(runs), "runs_finished": len(rows), "runs_skipped": skipped,
        "runs_computed": len(rows) - skipped, "runs_failed": sum(r["status"] != "ok" for r in rows),
        "complete": len(rows) == len(runs),
        "wall_time_s": round(time.perf_counter() - started, 2),
        "run_time_s_total": round(sum(r["wall_time_s"] or 0.0 for r in rows), 2),
        **info, "command": list(command) if command else None,
        "python": platform.python_version(), "numpy": np.__version__,
        "summary": summary,
        "rerun": rerun,
    }
    (out / "campaign.json").write_text(json.dumps(doc, indent=1))
    if plots:
        plot_campaign(out, rows, spec.methods)


# ------------------------------------------------------------- throughput

def measure_throughput(workers: Sequence[int] = (1, 2), runs: int = 8, iterations: int = 100,
                       method: str = "proposed") -> dict:
    """Learning runs per second of a LocalCluster of K worker processes for
    each K in `workers`: `runs` runs (variants 0..runs-1, seed 0, `method`,
    `iterations` trials each), timed from submission to the last result,
    after each worker has built its reference and observer (a per-worker
    cost paid once per campaign).  Returns {"K": runs/s, ..., "speedup":
    last/first, "run_s_K": mean wall time of one run inside its worker,
    "runs", "iterations"}.  On a shared machine read the two together: a
    run_s_2 well above run_s_1 means the second core was busy with other
    work, not that the orchestration costs."""
    from clutch_ilc.config.loader import load_config

    spec = CampaignSpec(variants=runs, seeds=(0,), methods=(method,), iterations=iterations)
    plan, _ = plan_runs(spec, load_config())
    result: dict = {}
    for k in workers:
        with dask_client(None, k) as client:
            warm = dataclasses.replace(plan[0], config=plan[0].config.with_values("learning", iterations=1))
            addresses = list(client.nthreads())
            client.gather([client.submit(run_one, warm, pure=False, workers=[a]) for a in addresses])
            t0 = time.perf_counter()
            rows = client.gather(client.map(run_one, plan, pure=False))
            wall = time.perf_counter() - t0
        failed = [r["error"] for r in rows if r["status"] != "ok"]
        if failed:
            raise ClutchIlcError(f"throughput run failed: {failed[0]}")
        result[str(k)] = len(plan) / wall
        result[f"run_s_{k}"] = float(np.mean([r["wall_time_s"] for r in rows]))
    ks = [str(k) for k in workers]
    result["speedup"] = result[ks[-1]] / result[ks[0]]
    result["runs"] = len(plan)
    result["iterations"] = iterations
    return result
