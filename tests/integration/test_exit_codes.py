"""The exit codes of docs/cli.md, case by case (issue 10, defect 6 and the table).

0 ok, 1 infeasible (check), 2 invalid input (one line), 3 a fault during a run, 4 an internal
error, 130 SIGINT, 143 SIGTERM (those two with real signals in test_stops.py), 141 a reader that goes away.
"""

from __future__ import annotations

import json
import shutil

import pytest

from fwformation.config.scenario import bundled_dir

from helpers import SMALL, THREE, run_cli, write


def _one_line(err):
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_check_feasible_and_infeasible_say_so_exactly(capsys, tmp_path):
    for name in ("paper_5_line", "paper_5_helix", "paper_10_table1"):
        code, out, err = run_cli(capsys, "check", name)
        assert code == 0, (name, err)
        last = out.strip().splitlines()[-1]
        assert last.startswith("feasible: every slot's exact speed and turn-rate needs are within its limits"), (name, last)
        assert "INFEASIBLE" not in out
    tight = SMALL.replace("follower: {alpha: 0.5, v: [14, 26]}", "follower: {alpha: 0.5, v: [20.5, 21]}")
    code, out, _ = run_cli(capsys, "check", write(tmp_path, tight))
    assert code == 1 and out.strip().splitlines()[-1] == "infeasible" and "INFEASIBLE: " in out


def test_an_internal_error_is_exit_4_with_the_summary_written(capsys, tmp_path, monkeypatch):
    from fwformation.sim import loop

    def broken(*a, **k):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(loop, "simulate", broken)
    out = tmp_path / "o"
    code, _, err = run_cli(capsys, "run", write(tmp_path, SMALL), "--out", out, "--no-plots")
    assert code == 4
    assert _one_line(err) == "error: internal failure: ZeroDivisionError: a bug (set FWFORMATION_DEBUG=1 for the traceback)"
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "fault" and "ZeroDivisionError: a bug" in s["error"]


NOISY = """
import sys, warnings
import numpy as np
from fwformation import backends
from fwformation.backends.kinematic import KinematicBackend
from fwformation.cli import main

class Noisy(KinematicBackend):
    def step(self, commands):
        st = super().step(commands)
        self.k = getattr(self, "k", 0) + 1
        with np.errstate(all="warn"):
            np.log(np.array([-1.0, 0.0]))  # numpy RuntimeWarnings, as a run that goes NaN gives
        warnings.warn("something a library says", UserWarning)
        if self.k == 10:
            st.g[1, 0, 3] = np.nan
        return st

backends.get_backend = lambda name, **kw: Noisy()
sys.exit(main(sys.argv[1:]))
"""


def test_a_fault_is_exit_3_and_warnings_never_reach_the_terminal(tmp_path):
    import os
    import subprocess
    import sys

    script = write(tmp_path, NOISY, "noisy.py")
    scn = write(tmp_path, SMALL)
    env = dict(os.environ, MPLBACKEND="Agg")

    def run(*flags):
        return subprocess.run([sys.executable, str(script), *flags, "run", str(scn), "--out", str(tmp_path / "o"), "--no-plots"],
                              capture_output=True, text=True, env=env, timeout=120)

    r = run()
    assert r.returncode == 3
    assert [ln for ln in r.stderr.splitlines() if not ln.startswith("WARNING: fwformation.sim.loop:")] == \
        ["fault: kinematic run ended at t = 0.20 s: the state is not finite (NaN) (F1)"], r.stderr
    r = run("-v")
    logged = [ln for ln in r.stderr.splitlines() if "fwformation.warnings" in ln]
    assert r.returncode == 3 and logged and all(ln.startswith("INFO: fwformation.warnings: ") for ln in logged), r.stderr
    assert any("RuntimeWarning: invalid value encountered in log" in ln for ln in logged)
    assert any("UserWarning: something a library says" in ln for ln in logged)
    assert "Traceback" not in r.stderr


@pytest.fixture
def fake_aircraft(tmp_path, monkeypatch):
    """An aircraft/ folder of our own: a copy of the aerosonde data beside an XML the test writes."""
    from fwformation.backends.jsbsim import airframe

    root = tmp_path / "aircraft"
    src = bundled_dir("aircraft") / "aerosonde"
    shutil.copytree(src, root / "aerosonde")
    monkeypatch.setattr(airframe, "bundled_dir", lambda kind: root)
    return root / "aerosonde" / "aerosonde.xml"


@pytest.mark.jsbsim
@pytest.mark.parametrize("xml,words", [
    ("", "is not well-formed XML"),
    ("<fdm_config><broken", "is not well-formed XML"),
    ("<?xml version='1.0'?><html></html>", "is not a JSBSim model (its root element is <html>"),
    (None, "is missing"),
    ("<?xml version='1.0'?><fdm_config name='aerosonde' version='2.0'><metrics><wingarea unit='FT2'> x </wingarea>"
     "</metrics></fdm_config>", "JSBSim could not load 'aerosonde'"),
], ids=["empty", "malformed", "not-a-model", "missing", "jsbsim-refuses"])
def test_a_broken_aircraft_model_is_invalid_input(capsys, tmp_path, fake_aircraft, xml, words):
    if xml is None:
        fake_aircraft.unlink()
    else:
        fake_aircraft.write_text(xml)
    out = tmp_path / "o"
    code, _, err = run_cli(capsys, "run", write(tmp_path, THREE), "--backend", "jsbsim", "--out", out, "--no-plots")
    line = _one_line(err)
    assert code == 2 and line.startswith("error: ") and words in line, line
    assert not out.exists()  # refused before anything was written (it was exit 3 and 1 before)


@pytest.mark.parametrize("argv,words", [
    (["--heading", "nan"], "--heading: must be a number of degrees"),
    (["--heading", "1e9"], "--heading: must be a number of degrees"),
    (["--airspeed", "500"], "--airspeed: 500 m/s is outside aerosonde's envelope"),
    (["--origin", "95,0,0"], "--origin: latitude must be within"),
    (["--aircraft", "/etc/x"], "--aircraft: an airframe name may hold only"),
    (["--fdm-hz", "1e9"], "--fdm-hz: must be at most 10000"),
    (["--duration", "inf"], "--duration: must be a positive number of seconds"),
    (["--sysid", "1.5"], "argument --sysid: invalid int value"),
    (["--mode", "99999999999"], "--mode: 99999999999 is outside 0..255"),  # the heartbeat's struct.error (exit 4)
    (["--mode", "-5"], "--mode: -5 is outside 0..255"),
    (["--autopilot", "ardupilot", "--mode", str(2**32)], f"--mode: {2**32} is outside 0..{2**32 - 1}"),
])
def test_vehicle_bad_flags_are_exit_2(capsys, argv, words):
    code, _, err = run_cli(capsys, "vehicle", "--url", "udpout:127.0.0.1:9", *argv)
    assert code == 2 and words in _one_line(err), err


def test_a_reader_that_goes_away_is_exit_141_and_no_error_line():
    # `fwformation check paper_10_table1 | head -0`: the pipe's reader closes before a line is written; Python
    # ignores SIGPIPE, so the write raises BrokenPipeError, which was "error: internal failure" with exit 4
    import os
    import subprocess
    import sys

    p = subprocess.Popen([sys.executable, "-m", "fwformation.cli", "check", "paper_10_table1"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, env=dict(os.environ, MPLBACKEND="Agg"))
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait(timeout=120) == 141, err
    assert err == "", err
