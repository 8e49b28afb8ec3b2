"""A campaign from plan to reports (`run_campaign`): plan the runs, connect
to Dask, hold the output folder, execute what the journal lacks, and write
the tables, campaign.json and the figures."""
from __future__ import annotations

import dataclasses
import json
import logging
import platform
import time
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from clutch_ilc.campaign.dask_runner import ProgressFn, Progress, check_scheduler_address, dask_client, execute_runs
from clutch_ilc.campaign.journal import JOURNAL, Journal
from clutch_ilc.campaign.lock import exclusive
from clutch_ilc.campaign.plan import CampaignSpec, RunSpec, campaign_config, plan_runs, variant_file
from clutch_ilc.campaign.plots import plot_campaign
from clutch_ilc.campaign.summary import summarize
from clutch_ilc.campaign.tables import table_rows, write_tables
from clutch_ilc.config.loader import Config
from clutch_ilc.outdir import output_folder

log = logging.getLogger(__name__)


@dataclass
class CampaignResult:
    out: Path
    rows: list[dict]          # one per run of the campaign, in plan order
    summary: dict             # per method, see `summary.summarize`
    computed: int             # runs executed now
    skipped: int              # runs taken from the journal
    wall_time_s: float


def run_campaign(spec: CampaignSpec, base: Config, out: Path, *, scheduler: str | None = None,
                 workers: int | None = None, connect_timeout: float = 20.0, retry_failed: bool = False,
                 plots: bool = True, on_progress: ProgressFn | None = None,
                 command: Sequence[str] | None = None, rerun: str | None = None) -> CampaignResult:
    """Plan, execute (resuming from `out`/runs.jsonl) and report a campaign.

    workers=0 runs serially in this process (no Dask); otherwise the runs go
    to the scheduler at `scheduler` or to a LocalCluster of `workers`
    processes.  Failed runs in the journal are skipped like finished ones
    unless `retry_failed`.  `command` and `rerun` (how to repeat a row) go
    into campaign.json as given.  The tables hold every row of the journal
    (this campaign's runs first); the summary and the figures are of this
    campaign's runs.  On an interrupt the rows finished so far are written
    out before the KeyboardInterrupt propagates."""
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
        stack.enter_context(output_folder(out, reuse=True, subfolders=("variants",)))
        stack.enter_context(exclusive(out))
        journal = Journal(out / JOURNAL)  # again, under the lock
        todo = pending(journal)
        skipped = len(runs) - len(todo)
        if skipped:
            log.info("%s: %d of %d runs already finished, skipped", out, skipped, len(runs))
        campaign_config(base, spec).write(out / "config.toml")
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
                _write_reports(out, spec, rows, table_rows(journal.rows.values(), runs), runs, skipped,
                               started, info, plots and not interrupted, command, rerun)
    wall = time.perf_counter() - started
    summary = summarize(rows, spec.methods)
    return CampaignResult(out=out, rows=rows, summary=summary, computed=len(rows) - skipped,
                          skipped=skipped, wall_time_s=wall)


def _write_reports(out, spec, rows, all_rows, runs, skipped, started, info, plots, command, rerun) -> None:
    write_tables(out, all_rows)
    summary = summarize(rows, spec.methods)
    doc = {
        "campaign": dataclasses.asdict(spec),
        "runs_planned": len(runs), "runs_finished": len(rows), "runs_skipped": skipped,
        "runs_computed": len(rows) - skipped, "runs_failed": sum(r["status"] != "ok" for r in rows),
        "complete": len(rows) == len(runs),
        "runs_in_tables": len(all_rows),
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
