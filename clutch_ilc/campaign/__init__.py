"""Robustness campaigns (SPEC §9): many plant variants x noise seeds x
methods, each one learning run of SPEC §7, executed on Dask.

A campaign is planned (`plan`) into `RunSpec`s, one per (variant j, noise
seed, method); each carries the run's whole effective `Config` (the
variant's [plant] factors, [noise] seed, [learning] iterations), so a worker
(`worker.run_one`) needs nothing else and the row it returns can be repeated
alone with `clutch-ilc learn --no-bus --config <out>/variants/vJJJJ.toml
--seed S --method M`.

Execution (`dask_runner`) goes to a `dask.distributed` client (a
`LocalCluster` of worker processes on 127.0.0.1 by default, or an existing
scheduler) or, with `workers=0`, runs serially in this process.  Every
finished run is appended at once as one JSON line to `runs.jsonl` in the
output folder, the journal (`journal`): a campaign killed at any point
resumes from it, skipping the runs whose key (variant, seed, method, config
hash) it holds.  `runner.run_campaign` does it all; `summary`, `tables` and
`plots` write the results, `lock` keeps a second campaign out of the
folder, `throughput` is the benchmark behind `clutch-ilc bench`.

Output folder:

    campaign.json        the campaign's settings, counts, wall time and the per-method summary
    config.toml          the base configuration (before the variant draw), with the campaign's iterations
    variants/vJJJJ.toml  the effective configuration of variant j (rerun a row with `learn`)
    runs.jsonl           the journal, one row per finished run (with its per-trial errors)
    runs.parquet         one row per run of the journal, with the per-trial max error and RMSE as list columns
    runs.csv             the same rows without the per-trial lists
    fig_campaign_converged.png   distribution of the converged max error per method
    fig_campaign_band.png        max error vs trial: median and 10-90 % band per method
"""
