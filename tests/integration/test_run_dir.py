"""A run directory holds one run: a lock, its own files only, nothing outside it (issue 10, defects 1, 2, 8, 9)."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys

import numpy as np
import pytest

from fwformation.backends.kinematic import KinematicBackend
from fwformation.config.scenario import load_scenario
from fwformation.io.rundir import open_run_dir
from fwformation.sim.loop import simulate
from fwformation.sim.recorder import AppendFile

from helpers import SMALL, run_cli, write

CLI = [sys.executable, "-m", "fwformation.cli"]
SEEDED = SMALL.replace("initial_error: {position: [3, -2, 1], euler_deg: [0, 3, -5]}",
                       "initial_error: {position_sigma_m: 3.0}")


def _first_rows(path, n=3):
    with open(path) as fh:
        next(fh)
        return [next(fh).strip().split(",") for _ in range(n)]


def test_a_locked_directory_refuses_a_second_run_naming_the_holder(capsys, tmp_path):
    out = tmp_path / "o"
    held = open_run_dir(out)
    try:
        code, _, err = run_cli(capsys, "run", write(tmp_path, SMALL), "--out", out)
    finally:
        held.release()
    assert code == 2
    assert err.strip() == (f"error: {out}: another fwformation process (pid {os.getpid()}) is writing this directory; "
                           "wait for it to end or choose another --out")
    assert sorted(p.name for p in out.iterdir()) == []  # nothing written, the lock file gone with its holder


def test_two_concurrent_runs_one_runs_one_exits_2_and_the_results_agree(tmp_path):
    """The first run flies paced to the wall clock (so it surely holds the directory), the second is
    refused naming it, then the first is stopped by SIGTERM: its files are seed 1's, whole and consistent."""
    import signal

    path = write(tmp_path, SEEDED)
    out = tmp_path / "o"
    env = dict(os.environ, MPLBACKEND="Agg")
    first = subprocess.Popen(CLI + ["run", str(path), "--out", str(out), "--seed", "1", "--duration", "60", "--realtime",
                                    "--no-plots", "--progress", "on"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, env=env)
    try:
        for line in first.stderr:  # flying (100 steps in): it holds the lock
            if "100/3000" in line:
                break
        second = subprocess.run(CLI + ["run", str(path), "--out", str(out), "--seed", "2", "--duration", "0.2", "--no-plots"],
                                capture_output=True, text=True, env=env, timeout=120)
        os.kill(first.pid, signal.SIGTERM)
        _, err1 = first.communicate(timeout=60)
    finally:
        if first.poll() is None:
            first.kill()
    assert second.returncode == 2 and f"(pid {first.pid}) is writing this directory" in second.stderr, second.stderr
    assert first.returncode == 143, err1
    s = json.loads((out / "summary.json").read_text())
    assert s["seed"] == 1 and s["status"] == "interrupted"
    with open(out / "kinematic.csv") as fh:
        lines = fh.read().splitlines()
    assert s["backends"]["kinematic"]["rows"] == len(lines) - 1 and (len(lines) - 1) % 3 == 0
    # the CSV is seed 1's: its first rows are what seed 1 starts from, not seed 2
    scn = load_scenario(path).with_seed(1).with_duration(0.02)
    g0 = simulate(scn, KinematicBackend()).g[0]
    rows = _first_rows(out / "kinematic.csv")
    assert np.allclose([[float(x) for x in r[2:5]] for r in rows], g0[:, :3, 3], rtol=0, atol=1e-6)
    assert sorted(p.name for p in out.iterdir()) == ["kinematic.csv", "summary.json"]


def test_an_earlier_runs_files_are_removed_and_never_listed(capsys, tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    for name in ("jsbsim.csv", "comparison.csv", "errors.png", "trajectories.png", "summary.json", "setpoints.csv"):
        (out / name).write_text("from an earlier run")
    (out / ".kinematic.csv.partial").write_text("the old fixed temporary name")
    (out / ".jsbsim.csv.4242.deadbeef.partial").write_text("a killed run's temporary")
    (out / ".kinematic.csv.1.x.partial").mkdir()  # not a file: left alone, and in nobody's way
    (out / "notes.txt").write_text("the user's")
    code, stdout, err = run_cli(capsys, "run", write(tmp_path, SMALL), "--out", out, "--no-plots")
    assert code == 0, err
    names = sorted(p.name for p in out.iterdir())
    assert names == [".kinematic.csv.1.x.partial", "kinematic.csv", "notes.txt", "summary.json"]
    assert stdout.strip().splitlines()[-1] == f"outputs: {out}/ (kinematic.csv, summary.json)"
    s = json.loads((out / "summary.json").read_text())
    assert s["outputs"] == ["kinematic.csv", "summary.json"] and list(s["backends"]) == ["kinematic"]


def test_temporary_names_are_per_process_and_modes_match(tmp_path):
    a, b = AppendFile(tmp_path / "x.csv"), AppendFile(tmp_path / "x.csv")
    assert a.tmp != b.tmp and f".x.csv.{os.getpid()}." in a.tmp.name and a.tmp.name.endswith(".partial")
    a.append(b"1\n")
    b.append(b"2\n")
    a.commit()
    b.commit()
    assert (tmp_path / "x.csv").read_text() == "2\n"  # the last rename wins, whole
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.csv"]


def test_summary_has_the_mode_of_the_csv(capsys, tmp_path):
    out = tmp_path / "o"
    code, _, err = run_cli(capsys, "run", write(tmp_path, SMALL), "--out", out, "--no-plots")
    assert code == 0, err
    mode = lambda p: stat.S_IMODE(os.stat(p).st_mode)  # noqa: E731
    umask = os.umask(0)
    os.umask(umask)
    assert mode(out / "summary.json") == mode(out / "kinematic.csv") == 0o666 & ~umask  # 0600 before


@pytest.mark.parametrize("name,expect", [("/tmp/fwformation-victim", "tmp-fwformation-victim"), ("../../escape", "escape")])
def test_a_scenario_name_is_one_safe_directory(capsys, tmp_path, monkeypatch, name, expect):
    monkeypatch.chdir(tmp_path)
    victim = tmp_path / "victim"
    code, stdout, err = run_cli(capsys, "run", write(tmp_path, SMALL.replace("name: small", f"name: {name}")), "--no-plots")
    assert code == 0, err
    assert (tmp_path / "out" / expect / "summary.json").is_file()
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [expect]
    assert not victim.exists() and not (tmp_path.parent / "escape").exists()
    assert json.loads((tmp_path / "out" / expect / "summary.json").read_text())["scenario"] == name


def test_output_paths_are_checked_before_the_run(capsys, tmp_path):
    path = write(tmp_path, SMALL)
    out = tmp_path / "o"
    assert run_cli(capsys, "run", path, "--out", out, "--no-plots")[0] == 0
    before = (out / "summary.json").read_bytes()
    (tmp_path / "fifo").parent.mkdir(exist_ok=True)
    os.mkfifo(tmp_path / "fifo")
    for acmi, words in ((tmp_path / "nodir" / "x.acmi", "does not exist"), (tmp_path, "is a directory"),
                        (tmp_path / "fifo", "is a FIFO"), (out / "summary.json", "is one of the run's own outputs"),
                        (out / ".fwformation.lock", "is one of the run's own outputs (.fwformation.lock)"),
                        (path, "is the run's own input"), (tmp_path / ("a" * 300 + ".acmi"), "File name too long")):
        scenario = path.read_bytes()
        code, _, err = run_cli(capsys, "run", path, "--out", out, "--acmi", acmi)
        assert code == 2 and words in err and len(err.strip().splitlines()) == 1, err
        assert (out / "summary.json").read_bytes() == before  # the earlier run is untouched
        assert path.read_bytes() == scenario
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, _, err = run_cli(capsys, "run", path, "--out", blocker)
    assert code == 2 and err.startswith(f"error: {blocker}: the output directory is a file, not a directory")
    code, _, err = run_cli(capsys, "run", path, "--out", blocker / "sub")
    assert code == 2 and err.startswith(f"error: {blocker / 'sub'}: cannot create the output directory")


def test_the_acmi_file_is_written_as_the_run_goes_and_listed(capsys, tmp_path):
    from fwformation.io.acmi import acmi_text

    path = write(tmp_path, SMALL)
    acmi = tmp_path / "run.acmi"
    code, stdout, err = run_cli(capsys, "run", path, "--out", tmp_path / "o", "--no-plots", "--acmi", acmi, "--acmi-rate", "5")
    assert code == 0, err
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["acmi"] == str(acmi)
    rec = simulate(load_scenario(path), KinematicBackend())
    from fwformation.constants import DEFAULT_ORIGIN

    assert acmi.read_text() == acmi_text(rec, origin=DEFAULT_ORIGIN, rate_hz=5.0, title="small")
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.endswith(".partial")) == []


def test_a_sweep_refuses_a_locked_directory_and_releases_its_own(capsys, tmp_path, monkeypatch):
    path = write(tmp_path, SMALL)
    out = tmp_path / "sw"
    held = open_run_dir(out)
    try:
        code, _, err = run_cli(capsys, "sweep", path, "--set", "controller.kp=0.5", "--duration", "0.1", "--out", out)
    finally:
        held.release()
    assert code == 2 and f"another fwformation process (pid {os.getpid()}) is writing this directory" in err
    assert not (out / "runs").exists()
    # a sweep that fails after taking the lock releases it: the next command into the directory is not refused
    from fwformation.analysis import sweep

    def refuse(*a, **k):
        raise sweep.SweepError("--scheduler: refused for the test")

    monkeypatch.setattr(sweep, "dask_client", refuse)
    code, _, err = run_cli(capsys, "sweep", path, "--set", "controller.kp=0.5", "--duration", "0.1", "--out", out)
    assert code == 2 and "refused for the test" in err
    held = open_run_dir(out)  # would raise OutputDirBusy if the sweep had kept it
    held.release()


def test_over_long_paths_and_unmakeable_directories_are_one_line(capsys, tmp_path):
    """Found by fuzzing: a path component over NAME_MAX was an internal error (ENAMETOOLONG, exit 4) wherever it
    was given, and a free-space warning came before the error of an output directory that cannot be made."""
    path = write(tmp_path, SMALL)
    long = tmp_path / ("a" * 300)
    for argv in (["check", f"{long}.yaml"], ["run", path, "--out", long, "--no-plots"]):
        code, out, err = run_cli(capsys, *argv)
        assert code == 2 and err.count("\n") == 1 and "File name too long" in err and out == "", (argv, err)
    code, _, err = run_cli(capsys, "run", path, "--out", "/proc/fwformation-test", "--no-plots")
    assert code == 2 and err.count("\n") == 1, err  # /proc has 0 bytes free: no warning before the error
    assert err.startswith("error: /proc/fwformation-test: cannot create the output directory"), err


def test_running_out_of_memory_is_a_fault_with_the_rows_kept(capsys, tmp_path, monkeypatch):
    """A MemoryError during the run (the estimate passed, the machine had less): exit 3, the rows so far and a
    summary that says so, not an internal error."""
    from fwformation.backends.kinematic import KinematicBackend

    real = KinematicBackend.step
    calls = {"n": 0}

    def starving(self, commands):
        calls["n"] += 1
        if calls["n"] == 40:
            raise MemoryError
        return real(self, commands)

    monkeypatch.setattr(KinematicBackend, "step", starving)
    out = tmp_path / "o"
    code, _, err = run_cli(capsys, "run", write(tmp_path, SMALL), "--out", out, "--no-plots")
    assert code == 3, err
    assert "out of memory" in err and "internal failure" not in err, err
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "fault" and s["backends"]["kinematic"]["status"] == "fault"
    assert 0 < s["backends"]["kinematic"]["rows"] <= 40 * 3
