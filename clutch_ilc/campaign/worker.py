"""One run of a campaign, as a worker executes it: the direct learning loop
of `clutch-ilc learn --no-bus` on the run's effective configuration, turned
into a row (SPEC §7 metrics plus the per-trial max error and RMSE)."""
from __future__ import annotations

import hashlib
import json
import logging
import threading
import time
from collections import OrderedDict

from clutch_ilc.campaign.plan import RunSpec
from clutch_ilc.config.factory import make_plant
from clutch_ilc.config.loader import Config
from clutch_ilc.learning.loop import run_learning
from clutch_ilc.learning.methods import build_method, shared_setup

log = logging.getLogger(__name__)

#: the trial-efficiency metrics of SPEC §7 that count trials (None: never got there)
TRIALS_TO = ("trials_to_5nm", "trials_to_2nm")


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
