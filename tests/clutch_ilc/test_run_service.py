"""A learning run and its resume (issue 17 items 2 and 6): a resume keeps
the run's mode and refuses a conflicting one in one line, the abort line
gives the whole resume command, a resume of a complete run keeps run.json's
command, opens no bus and says where it resumed, and a failed start leaves
no empty folder behind."""
from __future__ import annotations

import json
import shlex
import shutil
from pathlib import Path

import numpy as np
import pytest

from clutch_ilc.cli import main
from clutch_ilc.errors import OutputError
from clutch_ilc.learning import checkpoint
from clutch_ilc.learning import run as run_service
from clutch_ilc.learning.loop import DirectTrials, TrialDiscarded
from clutch_ilc.outdir import OutputExists, output_folder

FAST = ["--no-plots", "--quiet"]


def one_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def _trial_of(ck: Path) -> int:
    with np.load(ck) as z:
        return json.loads(str(z["meta"]))["trial"]


@pytest.fixture(scope="module")
def direct_run(tmp_path_factory):
    """A complete 3-trial run on the direct loop."""
    d = tmp_path_factory.mktemp("direct") / "run"
    assert main(["learn", "--no-bus", "--iterations", "3", "--out", str(d), *FAST]) == 0
    return d


# ------------------------------------------------------- the run's mode

class FakePath:
    """Stands in for the bus trial path (no bus, no ECU): trials come from the
    direct loop; records the mode each run asked for, and discards every
    attempt at trial `FakePath.discard_trial` while it is set."""

    modes: list = []
    discard_trial: int | None = None

    def __init__(self, cfg, mode, bus=None, open_bus=None):
        self.cfg, self.mode, self.observer = cfg, mode, None
        FakePath.modes.append(mode)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def source(self):
        from clutch_ilc.config.factory import make_plant

        inner = DirectTrials(make_plant(self.cfg), self.observer)

        class Source:
            def run_trial(self, i, u):
                if i == FakePath.discard_trial:
                    raise TrialDiscarded(f"trial {i}: no measurement", "meas_timeout")
                return inner.run_trial(i, u)
        return Source()

    def describe(self):
        return {"path": "bus", "interface": "fake", "channel": "none", "ecu": "none", "mode": self.mode.trials}


@pytest.fixture
def fake_bus(monkeypatch):
    FakePath.modes, FakePath.discard_trial = [], None
    monkeypatch.setattr(run_service, "TrialPath", FakePath)
    return FakePath


@pytest.mark.slow
def test_a_real_time_run_stops_with_the_whole_resume_command_and_resumes_in_real_time(fake_bus, tmp_path,
                                                                                        capsys, monkeypatch):
    out = tmp_path / "rt"
    fake_bus.discard_trial = 3
    argv = ["learn", "--realtime", "--iterations", "4", "--channel", "bench 1", "--out", str(out), *FAST]
    monkeypatch.setattr("sys.argv", ["clutch-ilc", *argv])
    rc = main(argv)
    line = one_line(capsys)
    assert rc == 1 and "trial 3 discarded 5 times in a row" in line
    ck = out / "proposed" / checkpoint.NAME
    assert _trial_of(ck) == 2 and f"checkpoint {ck}" in line
    resume = line.split("continue with: ", 1)[1]
    assert shlex.split(resume) == ["clutch-ilc", "learn", "--resume", str(out), "--realtime",
                                   "--channel", "bench 1", "--no-plots"]
    info = json.loads((out / "run.json").read_text())
    assert (info["trial_mode"], info["status"]) == ("realtime", "stopped")
    assert "trial 3 discarded 5 times" in info["stopped"]

    # resumed without --realtime: it goes on in real time
    fake_bus.discard_trial, fake_bus.modes = None, []
    argv = ["learn", "--resume", str(out), "--channel", "bench 1", *FAST]
    monkeypatch.setattr("sys.argv", ["clutch-ilc", *argv])
    assert main(argv) == 0
    assert [m.trials for m in fake_bus.modes] == ["realtime"]
    info = json.loads((out / "run.json").read_text())
    assert "--realtime" in info["command"] and info["status"] == "complete"
    assert [(h["command"], h["trial_mode"], h["resumed_at"], h["status"]) for h in info["history"]] == \
        [(["clutch-ilc", *argv], "realtime", {"proposed": 2}, "complete")]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["trial_path"]["mode"] == "realtime" and summary["methods"]["proposed"]["rmse_nm"][3] > 0


def _stored(direct_run, tmp_path, **changes) -> Path:
    d = tmp_path / "r"
    shutil.copytree(direct_run, d)
    info = json.loads((d / "run.json").read_text())
    info.update(changes)
    (d / "run.json").write_text(json.dumps(info))
    return d


@pytest.mark.parametrize("stored, flags, words", [
    (dict(trial_mode="lockstep"), ["--realtime"], "that run learns over the bus in lockstep, not in real time: "
                                                  "resume it without --realtime"),
    (dict(trial_mode="realtime"), ["--no-bus"], "that run learns over the bus in real time (--realtime), "
                                                "not on the direct loop: resume it without --no-bus"),
    (dict(), ["--realtime"], "that run learns on the direct loop (--no-bus), not in real time"),
    (dict(), ["--kernel", "q"], "that run uses the f64 kernels, not q: resume it without --kernel"),
    (dict(trial_mode="lockstep"), ["--no-bench-truth"], "that run takes its metrics from the ECU's bench truth: "
                                                          "resume it without --no-bench-truth"),
])
def test_a_resume_that_asks_for_another_mode_is_refused(direct_run, tmp_path, capsys, stored, flags, words):
    d = _stored(direct_run, tmp_path, **stored)
    before = (d / "run.json").read_text()
    assert main(["learn", "--resume", str(d), *flags, *FAST]) == 1
    assert f"error: --resume {d}: {words}" in one_line(capsys)
    assert (d / "run.json").read_text() == before


@pytest.mark.slow
def test_a_resume_keeps_the_kernel_and_the_direct_loop(direct_run, tmp_path, fake_bus, monkeypatch):
    d = _stored(direct_run, tmp_path, kernel="q")
    seen = []
    real = run_service.shared_setup
    monkeypatch.setattr(run_service, "shared_setup", lambda cfg, kernel: seen.append(kernel) or real(cfg, kernel=kernel))
    assert main(["learn", "--resume", str(d), *FAST]) == 0  # no --no-bus, no --kernel given
    assert seen == ["q"] and [m.trials for m in fake_bus.modes] == ["direct"]


# ---------------------------------------- a resume of a complete run

def test_a_no_op_resume_keeps_the_command_and_says_where_it_resumed(direct_run, tmp_path, capsys, monkeypatch):
    d = tmp_path / "done"
    shutil.copytree(direct_run, d)
    before = json.loads((d / "run.json").read_text())
    summary = (d / "summary.json").read_text()
    monkeypatch.setattr("sys.argv", ["clutch-ilc", "learn", "--resume", str(d), "--no-plots"])
    assert main(["learn", "--resume", str(d), "--no-plots"]) == 0
    err = capsys.readouterr().err
    assert "proposed: resumed after trial 3 of 3: nothing left to learn" in err and "trials in" not in err
    info = json.loads((d / "run.json").read_text())
    assert info["command"] == before["command"] and info["wall_time_s"] == before["wall_time_s"]
    assert {k: v for k, v in info.items() if k not in ("history", "resumed")} == \
        {k: v for k, v in before.items() if k != "resumed"}
    assert len(info["history"]) == 1 and info["history"][0]["resumed_at"] == {"proposed": 3}
    assert info["history"][0]["command"] == ["clutch-ilc", "learn", "--resume", str(d), "--no-plots"]
    assert (d / "summary.json").read_text() == summary


@pytest.mark.slow
def test_a_no_op_resume_of_a_bus_run_opens_no_bus(tmp_path, capsys):
    d = tmp_path / "bus"
    assert main(["learn", "--iterations", "2", "--out", str(d), *FAST]) == 0
    summary = (d / "summary.json").read_text()
    # an ECU "on the bus" that nobody runs: opening the bus would fail after 0.2 s
    assert main(["learn", "--resume", str(d), "--ecu", "bus", "--ecu-wait", "0.2", *FAST]) == 0, \
        capsys.readouterr().err
    assert (d / "summary.json").read_text() == summary


# --------------------------------------------- a failed start

@pytest.mark.slow
def test_a_failed_start_leaves_no_empty_output_folder(tmp_path, capsys):
    out = tmp_path / "new" / "run"
    rc = main(["learn", "--ecu", "bus", "--ecu-wait", "0.2", "--iterations", "2", "--out", str(out), *FAST])
    assert rc == 1 and "no ECU_Status on virtual:clutch-ilc within 0.2 s" in one_line(capsys)
    assert not (tmp_path / "new").exists()
    (tmp_path / "kept").mkdir()  # a folder the user made is the user's
    rc = main(["learn", "--ecu", "bus", "--ecu-wait", "0.2", "--out", str(tmp_path / "kept"), *FAST])
    assert rc == 1 and (tmp_path / "kept").is_dir()
    capsys.readouterr()


def test_output_folder_refuses_files_and_removes_only_what_it_made_empty(tmp_path):
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("")
    with pytest.raises(OutputExists, match="full exists and is not empty: say so"):
        with output_folder(tmp_path / "full", reuse=False, exists_hint="say so"):
            pass
    (tmp_path / "file").write_text("")
    with pytest.raises(OutputError, match="exists and is not a folder"):
        with output_folder(tmp_path / "file", reuse=True):
            pass
    with pytest.raises(KeyError):
        with output_folder(tmp_path / "a" / "b", reuse=False, subfolders=("v",)) as out:
            assert (out / "v").is_dir()
            raise KeyError
    assert not (tmp_path / "a").exists()
    with pytest.raises(KeyError):
        with output_folder(tmp_path / "c", reuse=False) as out:
            (out / "written").write_text("")
            raise KeyError
    assert (tmp_path / "c" / "written").exists()
