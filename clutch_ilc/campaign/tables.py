"""The campaign's result tables: runs.parquet (every column, the per-trial
lists included) and runs.csv (the scalar columns), one row per run of the
journal."""
from __future__ import annotations

import csv
from pathlib import Path
from typing import Iterable, Sequence

from clutch_ilc.campaign.plan import PLANT_KEYS, RunSpec, row_key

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


def table_rows(journal_rows: Iterable[dict], runs: Sequence[RunSpec]) -> list[dict]:
    """Every row of the journal, for the tables: the runs of this campaign in
    plan order, then the journal's other rows (of an earlier campaign in the
    same folder: other methods, seeds, variants or settings) ordered by
    variant, seed, method and config hash.  A re-run that asks for less
    keeps the rest in the tables, as the journal keeps it."""
    by_key = {row_key(r): r for r in journal_rows}
    planned = [by_key.pop(r.key) for r in runs if r.key in by_key]
    rest = sorted(by_key.values(), key=lambda r: (r["variant"], r["seed"], r["method"], r["config_hash"]))
    return planned + rest
