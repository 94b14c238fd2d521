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
