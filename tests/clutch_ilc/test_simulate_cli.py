"""`clutch-ilc simulate` and `clutch-ilc bench`: files, formats, one-line errors."""
import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from clutch_ilc import benchmarks
from clutch_ilc.cli import main
from clutch_ilc.config.loader import load_config
from clutch_ilc.learning.profiles import fill_profile

HEADER = ("t_s,current_ma,torque_meas_nm,torque_true_nm,torque_ref_nm,"
          "piston_pos_m,piston_ref_m,chamber_pressure_pa,spool_pos_m")
N = 400


def read_trial(path):
    with open(path, newline="") as fh:
        header = fh.readline().rstrip("\n")
        rows = list(csv.reader(fh))
    return header, np.array(rows, dtype=float)


@pytest.fixture(scope="module")
def fill_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "demo"
    rc = main(["simulate", "--profile", "fill", "--out", str(out), "--seed", "7"])
    return rc, out


def test_simulate_writes_csv_png_and_config(fill_run):
    rc, out = fill_run
    assert rc == 0
    header, table = read_trial(out / "trial.csv")
    assert header == HEADER
    assert table.shape == (N, 9)
    png = (out / "trial.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    cfg = load_config(out / "config.toml")
    assert cfg.noise.seed == 7  # --seed is part of the effective config
    assert cfg.to_dict() == load_config().with_values("noise", seed=7).to_dict()


def test_csv_columns_are_the_trial(fill_run):
    _, out = fill_run
    _, table = read_trial(out / "trial.csv")
    t, current, meas, true, ref, x_p, x_ref, pressure, x_s = table.T
    np.testing.assert_allclose(t, np.arange(N) * 1e-3, atol=1e-12)
    np.testing.assert_allclose(current, fill_profile(t), rtol=1e-9)
    assert np.abs(meas - true).max() < 3.0 + 1.5  # noise (3 sigma_w) + sensor lag (0.8 ms)
    assert np.abs(meas - true).max() > 0.1  # ... and there is noise
    assert ref[185] == pytest.approx(13.679, rel=1e-3)  # h(x_c) at t_c (SPEC §2 check)
    assert x_ref[0] == 0.0 and x_ref[185] == pytest.approx(1.456e-3, rel=1e-6)
    assert x_p[0] == 0.0 and x_p[-1] > 1.4e-3
    assert pressure.min() > 1.0e5 and np.abs(x_s).max() <= 0.5e-3


def test_profile_csv_round_trips(fill_run, tmp_path, capsys):
    _, out = fill_run
    rc = main(["simulate", "--profile", str(out / "trial.csv"), "--out", str(tmp_path), "--seed", "7"])
    assert rc == 0
    assert "trial.csv" in capsys.readouterr().out
    np.testing.assert_array_equal(read_trial(tmp_path / "trial.csv")[1], read_trial(out / "trial.csv")[1])


def test_constant_current(tmp_path):
    assert main(["simulate", "--current", "185", "--out", str(tmp_path)]) == 0
    _, table = read_trial(tmp_path / "trial.csv")
    assert np.all(table[:, 1] == 185.0)


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "Traceback" not in err[0]
    return err[0]


@pytest.mark.parametrize("rows", [N - 1, N + 1, 0])
def test_profile_of_wrong_length_is_refused(tmp_path, capsys, rows):
    path = tmp_path / "short.csv"
    path.write_text("current_ma\n" + "185\n" * rows)
    assert main(["simulate", "--profile", str(path), "--out", str(tmp_path / "o")]) == 1
    line = one_error_line(capsys)
    assert f"{rows} rows" in line and "400 ticks" in line
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("text, fragment", [
    ("current\n" + "185\n" * N, "current_ma column"),
    ("current_ma\n" + "185\n" * (N - 1) + "lots\n", "not a number"),
    ("current_ma\n" + "185\n" * (N - 1) + "-5\n", "outside 0..1200"),
])
def test_malformed_profile_is_refused(tmp_path, capsys, text, fragment):
    path = tmp_path / "p.csv"
    path.write_text(text)
    assert main(["simulate", "--profile", str(path), "--out", str(tmp_path / "o")]) == 1
    assert fragment in one_error_line(capsys)


@pytest.mark.parametrize("argv, fragment", [
    (["--current", "5000"], "outside 0..1200"),
    (["--current", "nan"], "outside 0..1200"),
    (["--profile", "/no/such/file.csv"], "cannot read profile"),
])
def test_bad_values_are_one_line(tmp_path, capsys, argv, fragment):
    assert main(["simulate", *argv, "--out", str(tmp_path / "o")]) == 1
    assert fragment in one_error_line(capsys)


def test_bad_options_exit_non_zero(capsys):
    with pytest.raises(SystemExit) as info:
        main(["simulate", "--current", "185", "--profile", "fill"])
    assert info.value.code != 0
    assert "not allowed with" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        main(["simulate", "--current", "lots"])
    assert info.value.code != 0


def test_help_documents_every_option(capsys):
    with pytest.raises(SystemExit) as info:
        main(["simulate", "--help"])
    assert info.value.code == 0
    text = capsys.readouterr().out
    for option in ("--current", "--profile", "--out", "--seed", "--config", "--kernel"):
        assert option in text
    assert "mA" in text and "current_ma" in text


def test_unwritable_output_is_one_line(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["simulate", "--current", "185", "--out", str(blocker / "sub")]) == 1
    assert "cannot write" in one_error_line(capsys)


def test_module_entry_point_runs(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "clutch_ilc", "simulate", "--current", "200",
                           "--out", str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert str(tmp_path / "trial.csv") in proc.stdout


# ---- bench ----

def test_bench_registry_adds_keys_by_one_function(monkeypatch):
    monkeypatch.setattr(benchmarks, "REGISTRY", dict(benchmarks.REGISTRY))

    @benchmarks.benchmark("dummy_ns")
    def dummy():
        return {"compiled": 1.0, "oracle": 4.0}

    assert list(benchmarks.REGISTRY)[0] == "plant_tick_ns"
    assert benchmarks.run_all(["dummy_ns"]) == {"dummy_ns": {"compiled": 1.0, "oracle": 4.0}}
    with pytest.raises(ValueError):
        benchmarks.benchmark("dummy_ns")(dummy)
    with pytest.raises(KeyError):
        benchmarks.run_all(["nope"])


def test_bench_json_and_table(monkeypatch, capsys):
    # the real plant bench takes ~2 s; the output format is what is tested here
    monkeypatch.setattr(benchmarks, "REGISTRY", {"plant_tick_ns": lambda: {"compiled": 8000.0,
                                                                          "oracle": 4.0e6}})
    assert main(["bench", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == {"plant_tick_ns": {"compiled": 8000.0, "oracle": 4.0e6}}
    assert main(["bench"]) == 0
    table = capsys.readouterr().out
    assert "plant_tick_ns" in table and "500 x" in table


def test_real_plant_bench_returns_both_kernels():
    result = benchmarks.REGISTRY["plant_tick_ns"]()
    assert set(result) == {"compiled", "oracle"}
    assert all(isinstance(v, float) and v > 0 for v in result.values())


def test_real_update_bench_times_every_law_and_the_oracles_are_slower():
    # the bench builds its laws as the CLI does: a change to the method wiring must not break it
    result = benchmarks.REGISTRY["ilc_update_us"]()
    for key in ("f64", "oracle", "q", "conventional_f64", "conventional_q", "norm_optimal",
                "norm_optimal_oracle", "robust_norm_optimal"):
        assert result[key] > 0, key
    assert result["norm_optimal_oracle/norm_optimal"] > 1     # dense O(N^3) against the O(N) sweeps


@pytest.mark.slow  # ~5 s: the observer design of the default configuration, then 3 x 10 trials
def test_real_frame_path_benches_time_the_compiled_and_the_python_codec():
    # the codec and lockstep rows as `bench --json` prints them: both codecs wired, numbers, no speed asserted
    codec = benchmarks.REGISTRY["codec_us"]()
    assert {"tick", "python_tick", "encode.TCU_ClutchCmd", "decode.ECU_Status"} <= set(codec)
    assert all(v > 0 for v in codec.values())
    rates = benchmarks.REGISTRY["lockstep_ticks_per_s"]()
    assert set(rates) == {"virtual", "python_can_virtual", "python_codec_virtual"}
    assert all(isinstance(v, int) and v > 0 for v in rates.values())
