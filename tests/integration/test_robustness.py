"""tools/robustness.py: a formation infeasible in the crosswind is not flown, and the table says so."""

from __future__ import annotations

import pytest

import helpers  # noqa: F401  - puts tools/ on sys.path
import robustness

pytestmark = pytest.mark.jsbsim


@pytest.fixture(scope="module")
def rb():
    return robustness


def test_a_formation_infeasible_in_the_crosswind_is_counted_apart(rb):
    # seed 0, Aerosonde case 22: a helix feasible in calm air, where 5 m/s of wind from the east takes F1's slot below
    # 18 m/s through the air downwind at t = 44.8 s (`check --backend jsbsim` in that wind says so)
    data = rb.random_scenario([0, 0, 22], "aerosonde", "helix", 80.0)
    task = {"data": data, "airframe": "aerosonde", "inner_loop": "energy", "field": "coherent", "case": 22,
            "kind": "helix", "label": "aerosonde-22", "ka": None}
    cw = rb.fly({**task, "weather": "crosswind"})
    assert cw["status"] == "infeasible" and cw["t_end_s"] == 0.0 and cw["worst_rms_2nd_half_m"] is None
    assert cw["message"].startswith("F1: 6-DOF: airspeed 17.") and "below the airframe's 18 m/s" in cw["message"], cw
    calm = rb.fly({**task, "data": {**data, "duration": 4.0}, "weather": "calm"})  # flown (a short run of it)
    assert calm["status"] == "ok" and calm["t_end_s"] == pytest.approx(4.0) and calm["worst_rms_2nd_half_m"] > 0
    ok = {**calm, "weather": "crosswind", "case": 0}
    row = next(x for x in rb.table([cw, ok], ["energy"]).splitlines() if "| crosswind |" in x)
    assert "| 1 (+1 infeasible) |" in row, row


def _doc(path, seed, values, weather="moderate"):
    import json

    rows = [{"airframe": "J3Cub", "weather": weather, "inner_loop": "energy", "case": i, "kind": "helix",
             "label": f"J3Cub-{i}", "status": "ok", "worst_rms_2nd_half_m": v, "worst_time_to_1m_s": 9.0}
            for i, v in enumerate(values)]
    path.write_text(json.dumps({"args": {"seed": seed}, "results": rows}))
    return str(path)


def test_pool_tables_several_outputs_and_refuses_a_formation_twice(rb, tmp_path, capsys):
    a = _doc(tmp_path / "a.json", 0, [0.1 * (i + 1) for i in range(20)])
    b = _doc(tmp_path / "b.json", "5,6", [2.0 + 0.1 * i for i in range(10)])
    assert rb.main(["--pool", a, b]) == 0
    row = next(x for x in capsys.readouterr().out.splitlines() if "| moderate |" in x)
    # 30 values: 0.1..2.0 and 2.0..2.9; the 90th percentile's upper bound at 30 cases is the largest (1 - 0.9^30 =
    # 0.958, with 29 of 30 below: 0.816), and the lower bound the 24th smallest (P(B >= 24) = 0.974, >= 25: 0.927)
    assert "| 30 |" in row and "**2.900 m**" in row and "2.30 .. 2.90 m" in row, row
    assert rb.main(["--pool", a, a]) == 2
    out, err = capsys.readouterr()
    assert out == "" and len(err.strip().splitlines()) == 1 and "counted twice" in err
    # a one-seed run's rows carry the seed, an older output's only its args ("0" or 0): the same formation either way
    c = _doc(tmp_path / "c.json", "0", [0.5])
    assert rb.main(["--pool", a, c]) == 2
    assert "counted twice" in capsys.readouterr().err


@pytest.mark.parametrize("text", ["not json", "[1, 2]", '{"results": [{"airframe": "J3Cub"}]}', '{"args": 3}'])
def test_pool_refuses_a_file_that_is_not_an_output_in_one_line(rb, tmp_path, capsys, text):
    bad = tmp_path / "bad.json"
    bad.write_text(text)
    assert rb.main(["--pool", str(bad)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and len(err.strip().splitlines()) == 1 and err.startswith(f"error: {bad}: not a robustness --json output")


def test_gust_margin_records_the_thin_slots_and_leaves_the_formation_out_when_asked(rb):
    # seed 5, J3Cub case 4: a climbing helix whose outer slot F5 keeps 1.86 m/s of climb margin in calm air, about
    # 1.2 sigma_w of moderate turbulence at its altitude (round 6's 4.52 m case): below the 1.5 sigma_w line
    data = rb.random_scenario([5, 2, 4], "J3Cub", "helix", 80.0)
    task = {"data": {**data, "duration": 4.0}, "airframe": "J3Cub", "inner_loop": "energy", "field": "coherent",
            "case": 4, "seed": 5, "kind": "helix", "label": "J3Cub-s5-4", "ka": None}
    flown = rb.fly({**task, "weather": "moderate"})
    assert flown["status"] == "ok" and "F5" in flown["gust_thin"], flown
    left = rb.fly({**task, "weather": "moderate", "gust_margin": True})
    assert left["status"] == "thin" and left["worst_rms_2nd_half_m"] is None and left["message"].startswith(
        ", ".join(flown["gust_thin"]) + ": climb or descent margin below 1.5 sigma_w"), left
    calm = rb.fly({**task, "weather": "calm", "gust_margin": True})  # no turbulence, nothing to warn of
    assert calm["status"] == "ok" and "gust_thin" not in calm
    row = next(x for x in rb.table([left, {**flown, "case": 0}], ["energy"]).splitlines() if "| moderate |" in x)
    assert "| 1 (+1 below the gust margin) |" in row, row


class _Bar:
    def __init__(self):
        self.n, self.closed = 0, False

    def update(self, k):
        self.n += k

    def close(self):
        self.closed = True


@pytest.mark.parametrize("workers", [1, 2])
def test_run_all_keeps_the_tasks_order_and_advances_the_bar_per_run(rb, workers):
    tasks = []
    for case, kind in ((0, "helix"), (1, "sturn"), (2, "helix")):
        data = rb.random_scenario([0, 0, case], "aerosonde", kind, 80.0)
        tasks.append({"data": {**data, "duration": 1.0 + case}, "airframe": "aerosonde", "inner_loop": "energy",
                      "field": "coherent", "case": case, "kind": kind, "label": f"aerosonde-{case}", "ka": None,
                      "weather": "calm"})
    bar = _Bar()
    out = rb.run_all(tasks, workers, bar)
    assert [r["case"] for r in out] == [0, 1, 2] and [r["t_end_s"] for r in out] == pytest.approx([1.0, 2.0, 3.0])
    assert bar.n == 3 and bar.closed


def test_run_all_on_a_dask_scheduler_gives_the_local_runs_numbers(rb, capsys):
    from fwformation.analysis.sweep import dask_client

    tasks = []
    for case, kind in ((0, "helix"), (1, "sturn")):
        data = rb.random_scenario([0, 0, case], "aerosonde", kind, 80.0)
        tasks.append({"data": {**data, "duration": 2.0}, "airframe": "aerosonde", "inner_loop": "energy",
                      "field": "coherent", "case": case, "kind": kind, "label": f"aerosonde-{case}", "ka": None,
                      "weather": "light"})
    local = rb.run_all(tasks, 1)
    with dask_client(workers=1) as client:  # a cluster of its own: the tool's functions travel with the runs
        bar = _Bar()
        remote = rb.run_all(tasks, 1, bar, scheduler=client.scheduler.address)
    assert bar.n == 2 and [r["case"] for r in remote] == [0, 1]
    for a, b in zip(local, remote):
        assert a["status"] == b["status"] == "ok" and a["worst_rms_2nd_half_m"] == b["worst_rms_2nd_half_m"]
    # a remote worker has fwformation but not tools/ (a local cluster's processes inherit this one's sys.path, so
    # the runs above cannot show it): what the scheduler is sent must load in an interpreter without tools/
    import os
    import subprocess
    import sys

    import cloudpickle

    blob = cloudpickle.dumps(rb.fly)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(helpers.TOOLS.parent)  # the project (fwformation), not tools/
    code = "import pickle, sys; f = pickle.loads(sys.stdin.buffer.read()); print(f.__name__, f.__module__)"
    done = subprocess.run([sys.executable, "-c", code], input=blob, capture_output=True, env=env, timeout=120)
    assert done.returncode == 0 and done.stdout.decode().split() == ["fly", "robustness"], done.stderr.decode()[-500:]
    assert rb.main(["--cases", "1", "--airframes", "aerosonde", "--weather", "calm", "--scheduler", "foo bar"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --scheduler: 'foo bar' is not a Dask scheduler address") and " runs on " not in err, err


def test_an_airframes_formations_do_not_depend_on_the_others_in_the_run(rb):
    # the docs' tables: the five-airframe runs, the C172R alone, the J3Cub with the C172R
    five = rb.seed_index(["aerosonde", "c172p", "J3Cub", "t6texan2", "c172r"])
    assert five == {"aerosonde": 0, "c172p": 1, "J3Cub": 2, "c172r": 3, "t6texan2": 4}
    assert rb.seed_index(["t6texan2"]) == {"t6texan2": 4} and rb.seed_index(["c172r"]) == {"c172r": 3}
    assert rb.seed_index(["J3Cub", "c172r"]) == {"J3Cub": 2, "c172r": 3}
    # any other airframe by its name alone: the same with or without the others, and not one of theirs
    alone = rb.seed_index(["f16"])["f16"]
    assert rb.seed_index(["aerosonde", "f16", "zz"])["f16"] == alone and alone >= 5
    assert rb.seed_index(["zz"])["zz"] != alone
