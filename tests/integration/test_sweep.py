"""Sweeps on Dask and a process pool, resuming, failing runs, --set input, seeded starts."""

from __future__ import annotations

import csv
import json
import os
import pickle
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest
import yaml

from fwformation.analysis import sweep
from fwformation.formation.ideal import initial_configurations, initial_errors
from fwformation.config.scenario import ScenarioError, parse_scenario

from helpers import SMALL, run_cli, write

pytestmark = pytest.mark.slow

# SMALL with seeded initial errors on both followers
MC = SMALL.replace(
    "initial_error: {position: [3, -2, 1], euler_deg: [0, 3, -5]}",
    "initial_error: {position: [3, -2, 1], euler_deg: [0, 3, -5], position_sigma_m: 2.0, attitude_sigma_deg: [1, 1, 4]}",
).replace(
    "initial_error: {position: [-2, 2, -1]}",
    "initial_error: {position: [-2, 2, -1], position_sigma_m: [1, 1, 0.5]}",
)
assert MC != SMALL


@pytest.fixture(scope="module")
def dask2():
    """One local Dask cluster of 2 worker processes for the library-level tests."""
    with sweep.dask_client(workers=2) as client:
        yield client


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _snapshot(d):
    return {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in sorted((d / "runs").iterdir())}


# ------------------------------------------------------------------ CLI
def test_2x2x2_sweep_on_dask_then_a_rerun_does_nothing_new(capsys, tmp_path):
    path = write(tmp_path, MC)
    out = tmp_path / "sw"
    argv = ["sweep", path, "--set", "controller.kp=0.5,1.0", "--set", "agents[1].offset[0]=-15,-20",
            "--seeds", "2", "--duration", "1", "--workers", "2", "--out", out, "--acmi"]
    code, stdout, err = run_cli(capsys, *argv)
    assert code == 0, err
    assert "8 new runs" in stdout and "local Dask cluster of 2 worker processes" in stdout
    rows = _rows(out / "sweep.csv")
    assert len(rows) == 8
    assert {(r["controller.kp"], r["agents[1].offset[0]"], r["seed"]) for r in rows} == {
        (kp, x, s) for kp in ("0.5", "1.0") for x in ("-15", "-20") for s in ("0", "1")}
    assert all(r["status"] == "ok" and r["message"] == "" for r in rows)
    for col in ("run", "wall_s", "worst_pos_err_rms_m", "F1.pos_err_rms_m", "F2.pos_err_final_m", "F1.saturated_frac"):
        assert col in rows[0]
    for r in rows:
        assert float(r["worst_pos_err_rms_m"]) == max(float(r["F1.pos_err_rms_m"]), float(r["F2.pos_err_rms_m"]))
    # seeds differ, parameters matter
    by = {(r["controller.kp"], r["agents[1].offset[0]"], r["seed"]): float(r["F1.pos_err_rms_m"]) for r in rows}
    assert by[("0.5", "-15", "0")] != by[("0.5", "-15", "1")]
    assert by[("0.5", "-15", "0")] != by[("1.0", "-15", "0")]
    # the per-run files, one ACMI each, the summary, the figures
    assert len(list((out / "runs").glob("*.json"))) == 8
    assert len(list((out / "acmi").glob("*.acmi"))) == 8
    assert (out / "acmi" / f"{rows[0]['run']}.acmi").read_text().startswith("FileType=text/acmi/tacview\nFileVersion=2.2\n")
    summary = json.loads((out / "sweep.json").read_text())
    assert summary["counts"] == {"ok": 8, "fault": 0, "infeasible": 0, "error": 0}
    assert summary["planned_runs"] == summary["recorded_runs"] == 8
    kp = summary["by_parameter"]["controller.kp"]
    assert set(kp) == {"0.5", "1.0"} and kp["0.5"]["runs"] == 4
    worst = sorted(float(r["worst_pos_err_rms_m"]) for r in rows if r["controller.kp"] == "0.5")
    assert kp["0.5"]["median_worst_rms_m"] == pytest.approx(np.median(worst))
    assert kp["0.5"]["p90_worst_rms_m"] == pytest.approx(np.percentile(worst, 90))
    # four runs: the p90's 95 % lower bound is the 2nd smallest (P(Binomial(4, 0.9) >= 2) = 0.9963, >= 3: 0.9477),
    # and there is no upper bound (1 - 0.9**4 < 0.95)
    assert kp["0.5"]["p90_worst_rms_bounds_m"] == [pytest.approx(worst[1]), None]
    assert "[95 % bounds" in stdout and "..?]" in stdout
    for name in ("box_controller_kp.png", "cdf_controller_kp.png", "box_agents_1_offset_0.png", "cdf_agents_1_offset_0.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert name in summary["plots"]
    before = _snapshot(out)
    csv_before = (out / "sweep.csv").read_text()
    code, stdout, err = run_cli(capsys, *argv)
    assert code == 0, err
    assert "8 already in" in stdout and "0 new runs" in stdout
    assert "Dask cluster" not in stdout  # nothing to do: no cluster started
    assert _snapshot(out) == before
    assert (out / "sweep.csv").read_text() == csv_before


def test_bad_set_arguments_exit_2_with_one_line(capsys, tmp_path):
    path = write(tmp_path, SMALL)
    cases = [
        (["--set", "controller.kp"], "error: --set controller.kp: expected KEY=VALUE"),
        (["--set", "controller.kpp=1"], f"error: {path}: controller.kpp: unknown key"),
        (["--set", "weather.rain=none,heavy"], f"error: {path}: weather: unknown key"),
        (["--set", "controller.kp=0.5,-1"], f"error: {path}: controller.kp: must be positive, got -1 (from --set controller.kp=-1)"),
        (["--set", "agents[7].offset[0]=1"], f"error: {path}: agents[7]: no such item: the list has 3"),
        (["--set", "agents[one]=1"], "error: --set agents[one]: bad list index"),
        (["--set", "controller.kp=[1"], "error: --set controller.kp: value '[1' is not valid YAML"),
        (["--set", "controller.kp=1", "--set", "controller.kp=2"], "error: --set controller.kp: given twice"),
        (["--set", "seed=1,2"], "error: --set seed: the seeds are set with --seeds"),
        (["--seeds", "0"], "error: --seeds: must be >= 1"),
        (["--backend", "warp"], "error: --backend: unknown backend 'warp'"),
        # found by fuzzing: a superscript two passed str.isdigit (exit 4), seeds past 2**63 - 1 were run as errors,
        # a plan of any size was built (200,000 seeds: 900 MB), an over-long directory name was an internal error
        (["--set", "agents[\u00b2].offset=1"], "error: --set agents[\u00b2].offset: bad list index"),
        (["--set", "agents[\uff11].offset=1"], "error: --set agents[\uff11].offset: bad list index"),
        (["--first-seed", str(2**63 - 1), "--seeds", "2"], "error: --first-seed, --seeds: the seeds must be at most 2**63 - 1"),
        (["--seeds", "100001"], "error: the sweep would plan 100,001 runs, over the 100,000 one sweep holds"),
        (["--set", "controller.kp=0.5,1", "--seeds", "50001"], "error: the sweep would plan 100,002 runs"),
        (["--backend", "jsbsim", "--set", "backend.fdm_hz=100", "--set", "backend.aircraft=nosuch"], f"error: {path}: backend.aircraft:"),  # the backend's own checks
    ]
    for extra, start in cases:
        code, out, err = run_cli(capsys, "sweep", path, "--out", tmp_path / "o", *extra)
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and lines[0].startswith(start), (extra, err)
    assert not (tmp_path / "o").exists()  # nothing ran, nothing was written
    long = tmp_path / ("o" * 300)
    code, out, err = run_cli(capsys, "sweep", path, "--out", long, "--dry-run")
    assert code == 2 and err.strip() == f"error: {long}: File name too long", err


def test_dry_run_and_flow_lists_in_values(capsys, tmp_path):
    path = write(tmp_path, SMALL)
    code, out, err = run_cli(capsys, "sweep", path, "--set", "agents[1].offset=[-15,-15,0],[-20,-20,0]",
                             "--set", "limits.follower={alpha: 0.5, v: [14, 26]}", "--seeds", "3", "--dry-run", "--out", tmp_path / "o")
    assert code == 0, err
    assert "6 runs (2 values of agents[1].offset x 1 value of limits.follower x 3 seeds)" in out
    assert not (tmp_path / "o").exists()


# ---------------------------------------------------------- library level
def test_failing_runs_are_recorded_and_the_sweep_goes_on(tmp_path, dask2):
    path = write(tmp_path, MC)
    # a follower speed range the slots cannot fly: infeasible, refused by the check gate
    plan = sweep.make_plan(path, ["limits.follower.v=[14,26],[19.9,20.1]"], [0], duration=0.5)
    tasks = [r.task(plan) for r in plan.runs]
    tasks.append(dict(tasks[0], hash="0" * 16, backend="warp"))  # raises inside the worker
    out = tmp_path / "o"
    results = sweep.run_tasks(tasks, out, dask2)
    by = {r["hash"]: r for r in results}
    assert by[tasks[0]["hash"]]["status"] == "ok"
    inf = by[tasks[1]["hash"]]
    assert inf["status"] == "infeasible" and "F1 is infeasible" in inf["message"] and "v_max = 20.1" in inf["message"]
    err = by["0" * 16]
    assert err["status"] == "error" and err["message"].startswith("ValueError: unknown backend 'warp'") and "Traceback" in err["traceback"]
    for t in tasks:
        assert json.loads((out / "runs" / f"{t['hash']}.json").read_text())["status"] == by[t["hash"]]["status"]
    # the CSV carries them with their reasons
    summary = sweep.write_outputs(plan, out, plots=True)
    assert summary["counts"] == {"ok": 1, "fault": 0, "infeasible": 1, "error": 0}
    rows = _rows(out / "sweep.csv")
    assert [r["status"] for r in rows] == ["ok", "infeasible"] and "infeasible" in rows[1]["message"]
    assert rows[1]["F1.pos_err_rms_m"] == ""
    # a rerun: errors are kept unless asked, infeasible runs are redone when allowed
    assert sweep.pending_runs(plan, out) == []
    plan.allow_infeasible = True
    assert [r.hash for r in sweep.pending_runs(plan, out)] == [tasks[1]["hash"]]


def test_a_lost_worker_is_an_error_result(tmp_path):
    path = write(tmp_path, SMALL)
    plan = sweep.make_plan(path, [], [0], duration=0.2)
    task = dict(plan.runs[0].task(plan), data=lambda: None)  # cannot be sent to a worker process
    with ProcessPoolExecutor(1) as pool:
        (res,) = sweep.run_tasks([task], tmp_path / "o", pool)
    assert res["status"] == "error" and res["message"].startswith("the worker failed:")
    assert sweep.pending_runs(plan, tmp_path / "o", retry_errors=True) == plan.runs


def test_same_seed_same_metrics_on_a_process_pool_and_on_dask(tmp_path, dask2):
    path = write(tmp_path, MC)
    plan = sweep.make_plan(path, ["controller.kp=0.5,1.0"], [3, 4], duration=1.0)
    tasks = [r.task(plan) for r in plan.runs]
    pickle.dumps(tasks)  # plain data
    with ProcessPoolExecutor(2) as pool:
        a = {r["hash"]: r for r in sweep.run_tasks(tasks, tmp_path / "pool", pool)}
    b = {r["hash"]: r for r in sweep.run_tasks(tasks, tmp_path / "dask", dask2)}
    c = sweep.run_one(tasks[0])  # and in this process
    assert set(a) == set(b) == {t["hash"] for t in tasks}
    for h in a:
        assert a[h]["status"] == b[h]["status"] == "ok"
        assert a[h]["followers"] == b[h]["followers"]  # bit for bit
        assert a[h]["root"] == b[h]["root"]
    assert c["followers"] == a[tasks[0]["hash"]]["followers"]
    assert a[tasks[0]["hash"]]["followers"] != a[tasks[1]["hash"]]["followers"]  # seeds 3 and 4 differ
    # every Dask run ran in one of the cluster's worker processes (not here), every pool run in one of the pool's
    workers = set(dask2.run(os.getpid).values())
    assert len(workers) == 2 and {r["pid"] for r in b.values()} <= workers and os.getpid() not in workers
    assert all(r["pid"] != os.getpid() for r in a.values()) and c["pid"] == os.getpid()


def test_set_paths_values_and_the_run_hash(tmp_path):
    assert sweep.parse_key("agents[1].offset[0]") == ("agents", 1, "offset", 0)
    assert sweep.parse_key("controller.kp") == ("controller", "kp")
    for bad in ("", "[1]", "a..b", "a[", "a[-1]", "a.b]"):
        with pytest.raises(sweep.SweepError):
            sweep.parse_key(bad)
    assert sweep.split_values("[1, 2, 3],{a: 1, b: 2},'x,y',4") == ["[1, 2, 3]", "{a: 1, b: 2}", "'x,y'", "4"]
    s = sweep.parse_set("agents[1].offset=[-10,0,0],[-20,0,0]")
    assert s.values == ([-10, 0, 0], [-20, 0, 0]) and s.texts == ("[-10,0,0]", "[-20,0,0]")
    assert sweep.parse_set("controller.virtual_parent_twist=exact,linear").values == ("exact", "linear")
    data = yaml.safe_load(SMALL)
    sweep.apply_value(data, ("controller", "ka"), 2.0, "f")
    sweep.apply_value(data, ("agents", 2, "offset", 1), 12, "f")
    assert data["controller"]["ka"] == 2.0 and data["agents"][2]["offset"] == [-10, 12, 0]
    with pytest.raises(ScenarioError, match="agents\\[5\\]: no such item"):
        sweep.apply_value(data, ("agents", 5, "offset"), 1, "f")
    parse_scenario(data, "f")
    # the run id: stable across processes, blind to key order, sensitive to what matters
    h = sweep.run_hash(data, "kinematic")
    assert sweep.run_hash(dict(reversed(list(data.items()))), "kinematic") == h
    assert sweep.run_hash(dict(data, seed=1), "kinematic") != h
    assert sweep.run_hash(dict(data, duration=1.0), "kinematic") != h
    assert sweep.run_hash(data, "jsbsim") != h
    code = f"import yaml; from fwformation.analysis import sweep; print(sweep.run_hash(yaml.safe_load({SMALL!r}) | {{'controller': {data['controller']!r}, 'agents': {data['agents']!r}}}, 'kinematic'))"
    other = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env={**os.environ, "PYTHONHASHSEED": "123"})
    assert other.stdout.strip() == h, other.stderr


# ------------------------------------------------------ seeded initial errors
def _scn(text=MC, seed=0):
    return parse_scenario(yaml.safe_load(text), "mc.yaml").with_seed(seed)


def test_seeded_initial_errors_same_seed_same_start():
    g1, g2 = initial_configurations(_scn(seed=5)), initial_configurations(_scn(seed=5))
    assert np.array_equal(g1, g2)
    g3 = initial_configurations(_scn(seed=6))
    assert not np.allclose(g1[1], g3[1]) and not np.allclose(g1[2, :3, 3], g3[2, :3, 3])
    assert np.array_equal(g1[0], g3[0])  # the leader has no sigma: the seed does not move it
    # in a fresh process: the same numbers
    code = ("import yaml, numpy as np; from fwformation.config.scenario import parse_scenario; "
            "from fwformation.formation.ideal import initial_errors; "
            f"p, a = initial_errors(parse_scenario(yaml.safe_load({MC!r}), 'mc.yaml').with_seed(5)); "
            "print(repr(p.tolist()), repr(a.tolist()))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    p, a = initial_errors(_scn(seed=5))
    assert res.stdout.strip() == f"{p.tolist()!r} {a.tolist()!r}", res.stderr


def test_seeded_initial_errors_have_the_stated_distribution():
    base = _scn()
    ps, as_ = zip(*(initial_errors(base.with_seed(s)) for s in range(400)))
    ps, as_ = np.array(ps), np.degrees(np.array(as_))
    # F1: fixed [3, -2, 1] m and [0, 3, -5] deg plus N(0, 2^2) per axis and N(0, [1, 1, 4]^2) per angle
    assert ps[:, 1].mean(axis=0) == pytest.approx([3, -2, 1], abs=0.35)
    assert ps[:, 1].std(axis=0) == pytest.approx([2, 2, 2], rel=0.15)
    assert as_[:, 1].mean(axis=0) == pytest.approx([0, 3, -5], abs=0.6)
    assert as_[:, 1].std(axis=0) == pytest.approx([1, 1, 4], rel=0.15)
    assert ps[:, 2].std(axis=0) == pytest.approx([1, 1, 0.5], rel=0.15)
    assert np.all(as_[:, 2] == 0) and np.all(ps[:, 0] == 0)
    # position and attitude draws are uncorrelated
    assert abs(np.corrcoef(ps[:, 1, 0], as_[:, 1, 2])[0, 1]) < 0.15


def test_run_seed_sets_the_start(capsys, tmp_path):
    path = write(tmp_path, MC)
    starts = {}
    for seed in (1, 2):
        out = tmp_path / f"o{seed}"
        code, _, err = run_cli(capsys, "run", path, "--out", out, "--no-plots", "--duration", "0.1", "--seed", str(seed))
        assert code == 0, err
        first = [r for r in _rows(out / "kinematic.csv") if r["t"] == "0.000000"]
        starts[seed] = np.array([[float(r[k]) for k in ("x", "y", "z")] for r in first])
        g = initial_configurations(_scn(seed=seed))
        assert starts[seed] == pytest.approx(g[:, :3, 3], abs=1e-6)
    assert not np.allclose(starts[1][1], starts[2][1])


@pytest.mark.parametrize("value,key,words", [
    ("position_sigma_m: -1", "position_sigma_m", "must not be negative, got -1"),
    ("position_sigma_m: [1, 2]", "position_sigma_m", "a non-negative number or a list of 3"),
    ("position_sigma_m: lots", "position_sigma_m", "a non-negative number or a list of 3"),
    ("attitude_sigma_deg: [1, -1, 0]", "attitude_sigma_deg[1]", "must not be negative"),
    ("attitude_sigma: 1", "attitude_sigma", "unknown key"),
])
def test_bad_sigmas_exit_2_with_one_line(capsys, tmp_path, value, key, words):
    text = SMALL.replace("initial_error: {position: [-2, 2, -1]}", f"initial_error: {{position: [-2, 2, -1], {value}}}")
    path = write(tmp_path, text)
    code, _, err = run_cli(capsys, "check", path)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert lines[0].startswith(f"error: {path}: agents[2].initial_error.{key}") and words in lines[0], lines[0]


def test_an_existing_scheduler_is_used_as_is(capsys, tmp_path, dask2):
    """--scheduler ADDRESS: the same command on someone else's cluster (here the fixture's)."""
    address = dask2.scheduler.address
    out = tmp_path / "o"
    code, stdout, err = run_cli(capsys, "sweep", write(tmp_path, MC), "--seeds", "2", "--duration", "0.5",
                                "--scheduler", address, "--out", out, "--no-plots")
    assert code == 0, err
    assert f"the Dask scheduler {address} (2 workers now)" in stdout
    rows = _rows(out / "sweep.csv")
    assert [r["seed"] for r in rows] == ["0", "1"] and all(r["status"] == "ok" for r in rows)
    assert not list(out.glob("*.png"))
    code, _, err = run_cli(capsys, "sweep", write(tmp_path, MC), "--scheduler", address, "--workers", "2", "--out", out)
    assert code == 2 and "--workers: applies to the local cluster only" in err


@pytest.mark.parametrize("address, why", [
    ("foo bar", "missing port number"), ("tcp://host", "missing port number"), ("udp://host:8786", "unknown address scheme"),
    ("tcp://:8786", "no host"), ("tcp://host:99999", "port 99999 is outside 1-65535"), ("tcp://host:x", "invalid literal"),
])
def test_a_scheduler_that_is_not_an_address_is_an_input_error(capsys, tmp_path, address, why):
    out = tmp_path / "o"
    code, stdout, err = run_cli(capsys, "sweep", write(tmp_path, MC), "--scheduler", address, "--out", out)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert lines[0].startswith(f"error: --scheduler: {address!r} is not a Dask scheduler address such as tcp://HOST:8786")
    assert why in lines[0], lines[0]
    assert stdout == "" and not out.exists()  # refused before the plan is made or the directory is created
