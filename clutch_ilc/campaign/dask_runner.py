"""Executing a campaign's runs: on a `dask.distributed` client (a
`LocalCluster` of worker processes on 127.0.0.1, or an existing scheduler)
or serially in this process, each finished row appended to the journal at
once, with a progress callback."""
from __future__ import annotations

import logging
import os
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Callable, Iterator, Sequence

from clutch_ilc.campaign import worker
from clutch_ilc.campaign.journal import Journal
from clutch_ilc.campaign.plan import RunSpec, SettingError
from clutch_ilc.errors import ClutchIlcError


class SchedulerError(ClutchIlcError, ConnectionError):
    """The Dask scheduler cannot be reached, or has no workers."""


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


def check_scheduler_address(address: str) -> None:
    """Refuse an address that names no host and port, before any connection attempt."""
    from distributed.comm import get_address_host_port

    try:
        get_address_host_port(address)
    except ValueError as exc:
        raise SettingError("scheduler", f"not a scheduler address like tcp://HOST:8786 ({exc})",
                           address) from None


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
        raise SettingError("workers", "must be >= 1 for a local cluster (0 runs serially)", n)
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
        yield run, worker.run_one(run)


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
            fut = client.submit(worker.run_one, run, pure=False,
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
                    row = worker.failed_row(run, f"{type(exc).__name__}: {exc}")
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
