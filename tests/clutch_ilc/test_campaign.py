"""Robustness campaigns (issue 10, SPEC §9): the variant draw, the rows,
Dask execution against a serial oracle, a scheduler by address, resume
after a kill, and that a row reruns alone with `clutch-ilc learn`.

Every campaign here is tiny (a few runs of a few trials) and uses a coarse
observer gain table, so a worker builds its observer in about a second.
Dask only listens on 127.0.0.1.
"""
from __future__ import annotations

import io
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from clutch_ilc.campaign import worker
from clutch_ilc.campaign.dask_runner import Progress, dask_client, execute_runs
from clutch_ilc.campaign.journal import JOURNAL, Journal
from clutch_ilc.campaign.lock import exclusive
from clutch_ilc.campaign.plan import CampaignSpec, RunSpec, law_section, plan_runs
from clutch_ilc.campaign.runner import run_campaign
from clutch_ilc.campaign.summary import summarize
from clutch_ilc.campaign.tables import SCALAR_COLUMNS, read_rows
from clutch_ilc.campaign.worker import failed_row, row_metrics
from clutch_ilc.cli import main
from clutch_ilc.commands.campaign import ProgressDisplay, parse_seeds, rerun_argv
from clutch_ilc.config.loader import load_config
from firmware_sim.settings import VARIANT_FACTORS, PlantSettings, plant_variant
from clutch_ilc.errors import ConfigError, OutputError
from firmware_sim.errors import PlantConfigError

ITER = 12


@pytest.fixture(scope="module")
def small_toml(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cfg") / "small.toml"
    path.write_text("[observer]\ntable_points = 24\n")
    return path


@pytest.fixture(scope="module")
def base(small_toml):
    return load_config(small_toml)


def _spec(**kw) -> CampaignSpec:
    args = dict(variants=2, seeds=(0,), methods=("proposed", "plead"), iterations=ITER)
    args.update(kw)
    return CampaignSpec(**args)


def _comparable(rows) -> dict:
    """Rows keyed by run, without the one column that must differ (wall time)."""
    return {(r["variant"], r["seed"], r["method"], r["config_hash"]):
            {k: v for k, v in r.items() if k != "wall_time_s"} for r in rows}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ------------------------------------------------------------ variant draw

def test_variant_draw_is_spec9():
    base = PlantSettings()
    v = plant_variant(base, spread=0.05, campaign_seed=0, variant=0, I_0_nominal=50.0)
    # pinned: default_rng([1, 0, 0]).uniform(-1, 1, 7)[0] = 0.02364325..., [6] = 0.65540519...
    assert v.K_mag_factor == pytest.approx(1.04 * (1 + 0.05 * 0.0236432479), rel=1e-9)
    assert v.K_mag_factor == pytest.approx(1.0412294489688267, rel=1e-14)
    assert v.I_0_offset_ma == pytest.approx(5.0 + 2 * 0.05 * 50.0 * 0.6554051877, rel=1e-9)
    for S, j in ((0, 0), (3, 7), (12, 999)):
        r = np.random.default_rng([1, S, j]).uniform(-1.0, 1.0, size=7)
        v = plant_variant(base, spread=0.1, campaign_seed=S, variant=j, I_0_nominal=50.0)
        for m, name in enumerate(VARIANT_FACTORS):
            assert getattr(v, name) == getattr(base, name) * (1 + 0.1 * r[m])
        assert v.I_0_offset_ma == base.I_0_offset_ma + 2 * 0.1 * 50.0 * r[6]
        # everything that is not a mismatch factor stays as in SPEC §3
        assert (v.m_s, v.k_ff, v.tau_fb, v.k_rs, v.c_p, v.sq_factor) == \
               (base.m_s, base.k_ff, base.tau_fb, base.k_rs, base.c_p, base.sq_factor)


def test_variant_draw_bounds_and_spread_zero():
    base = PlantSettings()
    assert plant_variant(base, spread=0.0, campaign_seed=4, variant=2, I_0_nominal=50.0) == base
    draws = [plant_variant(base, spread=0.05, campaign_seed=0, variant=j, I_0_nominal=50.0) for j in range(200)]
    for name in VARIANT_FACTORS:
        values = np.array([getattr(d, name) for d in draws])
        f = getattr(base, name)
        assert values.min() >= f * 0.95 and values.max() <= f * 1.05
        assert values.max() - values.min() > f * 0.08  # the draw spans its range
    assert len({d.K_mag_factor for d in draws}) == 200
    other = plant_variant(base, spread=0.05, campaign_seed=1, variant=0, I_0_nominal=50.0)
    assert other != draws[0]


@pytest.mark.parametrize("kw", [dict(spread=1.0), dict(spread=-0.1), dict(variant=-1), dict(campaign_seed=-2),
                                dict(variant=1.5)])
def test_variant_draw_refuses_bad_arguments(kw):
    args = dict(spread=0.05, campaign_seed=0, variant=0, I_0_nominal=50.0)
    args.update(kw)
    with pytest.raises(PlantConfigError):
        plant_variant(PlantSettings(), **args)


# ------------------------------------------------------------ metrics, plan

def test_row_metrics_take_the_summary_values():
    summary = {"max_error_nm": [9.0, 1.0], "rmse_nm": [3.0, 0.5], "converged_max_error_nm": 5.0,
               "converged_rmse_nm": 1.75, "monotonic": True, "input_roughness": 0.1,
               "trials_to_5nm": 2, "trials_to_2nm": None, "max_error_at_10": 7.0}
    row = row_metrics(summary)
    assert (row["trials_to_5nm"], row["trials_to_2nm"], row["max_error_at_10"]) == (2, None, 7.0)
    assert row["initial_max_error_nm"] == 9.0 and row["max_error_nm_per_trial"] == [9.0, 1.0]
    assert row["rmse_nm_per_trial"] == [3.0, 0.5] and row["monotonic"] is True


def test_plan_keys_and_hash(base):
    spec = _spec(variants=3, seeds=(0, 4))
    runs, variants = plan_runs(spec, base)
    assert len(runs) == spec.n_runs == 12 and sorted(variants) == [0, 1, 2]
    assert len({r.key for r in runs}) == 12
    again, _ = plan_runs(spec, base)
    assert [r.key for r in again] == [r.key for r in runs]
    r = runs[0]
    assert r.config.noise.seed == 0 and r.config.learning.iterations == ITER
    assert r.config.plant == plant_variant(base.plant, spread=0.05, campaign_seed=0, variant=0, I_0_nominal=50.0)
    # what changes the numbers changes the key: spread, campaign seed, iterations, kernel, law settings
    for other in (_spec(variants=3, seeds=(0, 4), spread=0.04), _spec(variants=3, seeds=(0, 4), campaign_seed=1),
                  _spec(variants=3, seeds=(0, 4), iterations=ITER + 1), _spec(variants=3, seeds=(0, 4), kernel="q")):
        assert plan_runs(other, base)[0][0].config_hash != r.config_hash
    # a law's own settings change its rows' keys, not the other laws'
    tuned, _ = plan_runs(spec, base.with_values("plead", L=0.3))
    for old, new in zip(runs, tuned):
        assert (old.config_hash != new.config_hash) == (old.method == "plead")
    assert law_section("proposed-literal", base.to_dict()) == "proposed"
    assert law_section("norm-optimal", {"norm_optimal": {}}) == "norm_optimal"


@pytest.mark.parametrize("kw, setting, word", [
    (dict(variants=0), "variants", "variants 0: must be"), (dict(seeds=()), "seeds", "seeds: no seed"),
    (dict(methods=("nope",)), "methods", "methods: unknown method"),
    (dict(iterations=0), "iterations", "iterations 0: must"), (dict(spread=1.5), "spread", "spread 1.5: must"),
    (dict(seeds=(1, 1)), "seeds", "seeds: a seed is listed twice"),
    (dict(campaign_seed=-1), "campaign_seed", "campaign_seed -1: must"),
    (dict(kernel="f32"), "kernel", "must be one of f64, q, target")])
def test_spec_refuses_bad_values_naming_the_setting(kw, setting, word):
    with pytest.raises(ConfigError, match=word) as info:
        _spec(**kw).validate()
    assert info.value.setting == setting and "--" not in str(info.value)


@pytest.mark.parametrize("argv, line", [
    (["--variants", "0"], "--variants 0: must be an integer >= 1"),
    (["--campaign-seed", "-1"], "--campaign-seed -1: must be an integer >= 0"),
    (["--seeds", "1,1"], "--seeds: a seed is listed twice"),
    (["--methods", "nope"], "--methods: unknown method(s) 'nope'"),
    (["--workers", "0", "--variants", "1", "--spread", "2"], "--spread 2.0: must lie in [0, 1)")])
def test_the_command_line_names_the_flag(tmp_path, capsys, argv, line):
    rc = main(["campaign", "--out", str(tmp_path / "c"), *argv])
    err = capsys.readouterr().err
    assert rc == 1 and err.count("\n") == 1 and f"error: {line}" in err
    assert not (tmp_path / "c").exists()


def test_parse_seeds():
    assert parse_seeds("0-2") == (0, 1, 2)
    assert parse_seeds("0,3,5-6") == (0, 3, 5, 6)
    for bad in ("2-1", "a", "", "1,,2"):
        with pytest.raises(ConfigError, match="--seeds"):
            parse_seeds(bad)


def test_summary_statistics():
    def row(m, c, mono, t2, status="ok"):
        return {"method": m, "status": status, "converged_max_error_nm": c, "monotonic": mono,
                "trials_to_5nm": 3, "trials_to_2nm": t2, "max_error_at_10": 4.0}
    rows = [row("a", c, c < 1.5, t) for c, t in ((1.0, 40), (1.2, 60), (1.4, 80), (3.0, None))]
    rows.append({"method": "a", "status": "failed"})
    s = summarize(rows, ["a", "b"])["a"]
    assert s["runs"] == 5 and s["failed"] == 1
    assert s["converged_max_error_nm"]["median"] == pytest.approx(1.3)
    assert s["converged_max_error_nm"]["worst"] == 3.0
    assert s["share_monotonic"] == pytest.approx(3 / 5)
    assert s["share_converged_under_2nm"] == pytest.approx(3 / 5)
    assert s["trials_to_2nm"] == {"median": 60, "p90": None, "worst": None, "never": 1}
    assert s["trials_to_5nm"]["worst"] == 3
    assert summarize(rows, ["b"])["b"]["runs"] == 0
    json.dumps(s)  # campaign.json takes it as is


def test_journal_drops_a_torn_line(tmp_path):
    j = Journal(tmp_path / "runs.jsonl")
    j.append({"variant": 0, "seed": 0, "method": "plead", "config_hash": "h", "status": "ok"})
    j.close()
    with open(tmp_path / "runs.jsonl", "a") as fh:
        fh.write('{"variant": 1, "seed": 0, "meth')  # killed while writing
    j = Journal(tmp_path / "runs.jsonl")
    assert list(j.rows) == [(0, 0, "plead", "h")]
    j.append({"variant": 2, "seed": 0, "method": "plead", "config_hash": "h", "status": "ok"})
    j.close()
    assert len(Journal(tmp_path / "runs.jsonl").rows) == 2


def test_progress_lines_without_a_terminal():
    class Tty(io.StringIO):
        def isatty(self):
            return True

    failed = {"status": "failed", "variant": 3, "seed": 1, "method": "plead", "error": "DivergenceError: x"}
    for stream in (io.StringIO(), Tty()):
        show = ProgressDisplay(stream=stream)
        p = Progress(total=40, skipped=4)
        show(p)
        for k in range(36):
            p.done, p.running = k + 1, 2 if k < 34 else 1
            p.failed, p.row = (1, failed) if k == 10 else (p.failed, {"status": "ok"})
            show(p)
        show.close()
        text = stream.getvalue()
        assert "variant 3 seed 1 plead failed: DivergenceError: x" in text
        if isinstance(stream, Tty):
            assert "\r" in text and "running" in text  # the tqdm bar
        else:
            assert "\r" not in text
            lines = text.splitlines()
            assert 3 <= len(lines) <= 24
            assert lines[-1].startswith("campaign: 40/40 runs done (4 from an earlier run), 1 running, 1 failed")


# --------------------------------------------------------- execution on Dask

def test_local_cluster_rows_equal_serial_rows_and_failures_are_recorded(base, tmp_path):
    runs, _ = plan_runs(_spec(), base)
    bad = RunSpec(variant=9, seed=0, method="no-such-law", kernel="f64", campaign_seed=0, spread=0.05,
                     config=runs[0].config, config_hash=runs[0].config_hash, config_file="variants/v0009.toml")
    runs.append(bad)
    serial = [worker.run_one(r) for r in runs]
    seen = []
    with dask_client(None, 2) as client:
        assert len(client.nthreads()) == 2
        rows = execute_runs(runs, Journal(tmp_path / "runs.jsonl"), client=client,
                               on_progress=lambda p: seen.append((p.done, p.failed, p.running)))
    assert _comparable(rows) == _comparable(serial)
    journal = Journal(tmp_path / "runs.jsonl").rows
    assert _comparable(journal.values()) == _comparable(serial)
    assert seen[-1] == (5, 1, 0) and max(r for _d, _f, r in seen) == 2
    by_key = {(r["variant"], r["method"]): r for r in rows}
    failed = by_key[(9, "no-such-law")]
    assert failed["status"] == "failed" and failed["error"].startswith("ConfigError: unknown method")
    ok = [r for r in rows if r["status"] == "ok"]
    assert len(ok) == 4 and all(len(r["max_error_nm_per_trial"]) == ITER for r in ok)
    # the variants are different plants: the same law learns differently on them
    assert by_key[(0, "proposed")]["max_error_nm_per_trial"] != by_key[(1, "proposed")]["max_error_nm_per_trial"]


@pytest.fixture
def scheduler_on_loopback():
    """A Dask scheduler and one worker as separate processes, every port of
    both on 127.0.0.1; stopped by pid at the end, and both also stop by
    themselves if orphaned (idle / death timeouts)."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "dask"]
    procs = [subprocess.Popen([*dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard", "--dashboard-address", "127.0.0.1:0", "--idle-timeout", "300"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        procs.append(subprocess.Popen([*dask, "worker", address, "--host", "127.0.0.1", "--nthreads", "1",
                                       "--no-nanny", "--no-dashboard", "--dashboard-address", "127.0.0.1:0",
                                       "--death-timeout", "60"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        yield address
    finally:
        for proc in reversed(procs):
            proc.terminate()
        for proc in reversed(procs):
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def test_campaign_on_a_running_scheduler(base, small_toml, tmp_path, scheduler_on_loopback, capsys):
    out = tmp_path / "camp"
    rc = main(["campaign", "--variants", "2", "--seeds", "1", "--methods", "plead,proposed",
               "--iterations", str(ITER), "--config", str(small_toml), "--out", str(out),
               "--scheduler", scheduler_on_loopback, "--connect-timeout", "60", "--no-plots", "--quiet"])
    assert rc == 0, capsys.readouterr().err
    doc = json.loads((out / "campaign.json").read_text())
    assert doc["executor"] == scheduler_on_loopback and doc["workers"] == 1 and doc["complete"]
    runs, _ = plan_runs(_spec(seeds=(1,), methods=("plead", "proposed")), base)
    assert _comparable(read_rows(out)) == _comparable(worker.run_one(r) for r in runs)


def test_unreachable_scheduler_is_one_line(small_toml, tmp_path, capsys):
    out = tmp_path / "never"
    address = f"tcp://127.0.0.1:{_free_port()}"  # nothing listens there
    rc = main(["campaign", "--variants", "1", "--seeds", "0", "--iterations", "2", "--config", str(small_toml),
               "--out", str(out), "--scheduler", address, "--connect-timeout", "1"])
    err = capsys.readouterr().err
    assert rc == 1
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"clutch-ilc campaign: error: cannot reach the Dask scheduler at {address} within 1 s")
    assert not out.exists()  # nothing written for a campaign that never started
    rc = main(["campaign", "--out", str(out), "--scheduler", "no-port-here"])
    err = capsys.readouterr().err
    assert rc == 1 and "not a scheduler address" in err and err.count("\n") == 1


# ------------------------------------------------------- resume after a kill

def test_killed_campaign_resumes_without_recomputing(base, small_toml, tmp_path, monkeypatch):
    out = tmp_path / "camp"
    spec = _spec(variants=3, seeds=(0, 1), iterations=40)
    argv = [sys.executable, "-m", "clutch_ilc", "campaign", "--variants", "3", "--seeds", "0-1",
            "--methods", "proposed,plead", "--iterations", "40", "--config", str(small_toml),
            "--out", str(out), "--workers", "1", "--no-plots"]
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    journal = out / JOURNAL
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if journal.exists() and journal.read_text().count("\n") >= 2:
                break
            time.sleep(0.02)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the campaign, its cluster and workers: one process group
        proc.wait()
    before = Journal(journal).rows
    assert 2 <= len(before) < spec.n_runs, "the campaign must be killed halfway"
    assert not (out / "campaign.json").exists()

    computed = []
    real = worker.run_one
    monkeypatch.setattr(worker, "run_one", lambda run: computed.append(run.key) or real(run))
    result = run_campaign(spec, base, out, workers=0, plots=False)
    all_keys = {r.key for r in plan_runs(spec, base)[0]}
    assert set(computed).isdisjoint(before) and set(computed) | set(before) == all_keys
    assert len(computed) == len(set(computed)) == spec.n_runs - len(before)
    assert (result.computed, result.skipped) == (len(computed), len(before))
    final = _comparable(read_rows(out))
    assert set(final) == all_keys
    kept = _comparable(before.values())
    assert all(final[k] == kept[k] for k in kept)
    doc = json.loads((out / "campaign.json").read_text())
    assert doc["complete"] and doc["runs_skipped"] == len(before)

    computed.clear()
    run_campaign(spec, base, out, workers=0, plots=False)
    assert computed == []


def test_failed_runs_are_kept_unless_retried(base, tmp_path, monkeypatch):
    spec = _spec(variants=1, methods=("plead",), iterations=3)
    run = plan_runs(spec, base)[0][0]
    out = tmp_path / "camp"
    out.mkdir()
    Journal(out / JOURNAL).append(failed_row(run, "KilledWorker: lost"))
    computed = []
    real = worker.run_one
    monkeypatch.setattr(worker, "run_one", lambda r: computed.append(r.key) or real(r))
    result = run_campaign(spec, base, out, workers=0, plots=False)
    assert computed == [] and result.rows[0]["error"] == "KilledWorker: lost"
    result = run_campaign(spec, base, out, workers=0, plots=False, retry_failed=True)
    assert computed == [run.key] and result.rows[0]["status"] == "ok"
    assert read_rows(out)[0]["status"] == "ok"


def test_two_campaigns_cannot_write_one_folder(base, tmp_path):
    out = tmp_path / "camp"
    out.mkdir()
    with exclusive(out):
        with pytest.raises(OutputError, match="another campaign is writing"):
            run_campaign(_spec(variants=1, methods=("plead",), iterations=2), base, out, workers=0)
    assert not (out / JOURNAL).exists()


# ------------------------------------------- outputs, and one row rerun alone

def test_cli_outputs_and_a_row_reruns_alone_with_learn(small_toml, tmp_path, capsys):
    out = tmp_path / "camp"
    rc = main(["campaign", "--variants", "2", "--seeds", "0,3", "--methods", "proposed,plead",
               "--iterations", str(ITER), "--config", str(small_toml), "--out", str(out), "--workers", "0"])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    assert "8 runs" in captured.out and "converged max error" in captured.out
    rows = read_rows(out)
    assert len(rows) == 8 and all(r["status"] == "ok" for r in rows)
    import csv
    with open(out / "runs.csv") as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == 8 and set(SCALAR_COLUMNS) == set(table[0])
    assert float(table[3]["converged_max_error_nm"]) == rows[3]["converged_max_error_nm"]
    doc = json.loads((out / "campaign.json").read_text())
    assert doc["summary"]["plead"]["runs"] == 4 and doc["runs_computed"] == 8
    for fig in ("fig_campaign_converged.png", "fig_campaign_band.png"):
        assert (out / fig).stat().st_size > 10_000

    row = next(r for r in rows if r["variant"] == 1 and r["seed"] == 3 and r["method"] == "proposed")
    argv = rerun_argv(out / row["config_file"], row["seed"], row["method"], row["kernel"])
    assert argv[:2] == ["clutch-ilc", "learn"]
    rc = main([*argv[1:], "--out", str(tmp_path / "alone"), "--no-plots", "--quiet"])
    assert rc == 0, capsys.readouterr().err
    alone = json.loads((tmp_path / "alone" / "summary.json").read_text())["methods"]["proposed"]
    assert alone["max_error_nm"] == row["max_error_nm_per_trial"]
    assert alone["rmse_nm"] == row["rmse_nm_per_trial"]
    assert alone["converged_max_error_nm"] == row["converged_max_error_nm"]
    assert alone["monotonic"] == row["monotonic"]
    for k in ("trials_to_5nm", "trials_to_2nm", "max_error_at_10", "input_roughness"):
        assert alone[k] == row[k]


def test_a_target_kernel_campaign_row_reruns_alone_with_learn(small_toml, tmp_path, capsys):
    """--kernel target reaches the runs: norm-optimal's rows are the float32
    kernel's (a learn --kernel target of the row gives them to the last digit,
    and they are not the float64 run's)."""
    rows = {}
    for kernel in ("f64", "target"):
        out = tmp_path / kernel
        rc = main(["campaign", "--variants", "1", "--seeds", "0", "--methods", "norm-optimal", "--iterations", "4",
                   "--config", str(small_toml), "--out", str(out), "--workers", "0", "--no-plots",
                   "--kernel", kernel])
        assert rc == 0, capsys.readouterr().err
        (rows[kernel],) = read_rows(out)
    row = rows["target"]
    assert row["kernel"] == "target" and row["status"] == "ok"
    assert row["max_error_nm_per_trial"] != rows["f64"]["max_error_nm_per_trial"]
    argv = rerun_argv(tmp_path / "target" / row["config_file"], row["seed"], row["method"], row["kernel"])
    assert argv[-2:] == ["--kernel", "target"]
    rc = main([*argv[1:], "--out", str(tmp_path / "alone"), "--no-plots", "--quiet"])
    assert rc == 0, capsys.readouterr().err
    alone = json.loads((tmp_path / "alone" / "summary.json").read_text())["methods"]["norm-optimal"]
    assert alone["max_error_nm"] == row["max_error_nm_per_trial"]


def test_config_toml_records_the_iterations_the_campaign_ran(small_toml, tmp_path, capsys):
    out = tmp_path / "camp"
    assert load_config(small_toml).learning.iterations != 3
    rc = main(["campaign", "--variants", "1", "--seeds", "0", "--methods", "plead", "--iterations", "3",
               "--config", str(small_toml), "--out", str(out), "--workers", "0", "--no-plots", "--quiet"])
    assert rc == 0, capsys.readouterr().err
    written = load_config(out / "config.toml")
    assert written.learning.iterations == 3
    assert written.with_values("learning", iterations=300).to_dict() == \
        load_config(small_toml).with_values("learning", iterations=300).to_dict()  # else the base, unchanged
    assert load_config(out / "variants" / "v0000.toml").learning.iterations == 3


def test_a_rerun_with_fewer_methods_keeps_every_row_in_the_tables(small_toml, tmp_path, capsys):
    import csv

    out = tmp_path / "camp"
    argv = ["campaign", "--variants", "1", "--seeds", "0", "--iterations", "3", "--config", str(small_toml),
            "--out", str(out), "--workers", "0", "--no-plots", "--quiet"]
    assert main([*argv, "--methods", "proposed,plead"]) == 0, capsys.readouterr().err

    def csv_rows():
        with open(out / "runs.csv") as fh:
            return {r["method"]: r for r in csv.DictReader(fh)}

    first, first_parquet = csv_rows(), {r["method"]: r for r in read_rows(out)}
    assert sorted(first) == ["plead", "proposed"]
    assert main([*argv, "--methods", "plead"]) == 0, capsys.readouterr().err
    assert csv_rows() == first
    assert {r["method"]: r for r in read_rows(out)} == first_parquet
    doc = json.loads((out / "campaign.json").read_text())
    assert list(doc["summary"]) == ["plead"] and doc["runs_planned"] == 1 and doc["runs_skipped"] == 1
    assert doc["runs_in_tables"] == 2 and len(Journal(out / JOURNAL).rows) == 2
