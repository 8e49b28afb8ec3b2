"""Campaign throughput, for `clutch-ilc bench` (clutch_ilc.benchmarks):
learning runs per second of a LocalCluster of K worker processes."""
from __future__ import annotations

import dataclasses
import time
from typing import Sequence

import numpy as np

from clutch_ilc.campaign.dask_runner import dask_client
from clutch_ilc.campaign.plan import CampaignSpec, plan_runs
from clutch_ilc.campaign.worker import run_one
from clutch_ilc.errors import ClutchIlcError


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
