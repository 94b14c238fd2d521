"""tools/error_predictors.py: a random formation's calm-air margins against closed forms, and the correlations."""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest

import helpers  # noqa: F401  - puts tools/ on sys.path
import error_predictors as ep
import robustness

pytestmark = pytest.mark.jsbsim


@pytest.fixture(scope="module")
def helix():
    """Seed 0's first J3Cub formation (a climbing helix: a constant twist) and its margins in moderate turbulence."""
    data = robustness.random_scenario([0, 2, 0], "J3Cub", "helix", 80.0)
    return data, ep.formation_margins(data, "moderate")


def test_a_helix_climb_margin_is_the_closed_form(helix):
    from fwformation.backends.jsbsim.airframe import find_airframe
    from fwformation.config.scenario import parse_scenario
    from fwformation.formation.ideal import ideal_formation

    data, m = helix
    scn = parse_scenario(copy.deepcopy(data), "helix")
    xi0 = np.asarray(scn.reference.twist(0.0), dtype=float)
    w, v = xi0[:3], xi0[3:]
    h, _, _, _ = ideal_formation(scn, xi0)
    # on a screw about the vertical every point climbs at the reference's rate, and a slot's speed is |v + w x p|
    gam = math.radians(data["reference"]["initial"]["euler_deg"][1])
    climb = data["reference"]["v"] * math.sin(gam)
    speeds = [np.linalg.norm(v + np.cross(w, h[k, :3, 3])) for k in range(scn.dag.n)]
    lim = find_airframe("J3Cub").limits
    table = np.asarray(lim["climb_rate_table"], dtype=float)
    expected = min(np.interp(s, table[:, 0], table[:, 1]) for s in speeds) - climb
    # the scenario's twist is rounded to 6 decimals, so its axis leans off the vertical by delta and the path's
    # pitch swings over 2 delta round the turn (the initial heading at one end): its climb by up to 2 V delta
    c, s = math.cos(gam), math.sin(gam)
    w_ned = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]) @ w
    delta = math.acos(abs(w_ned[2]) / np.linalg.norm(w_ned))
    assert 0 < delta < 1e-4 and climb > 0.05
    assert m["climb_margin"] == pytest.approx(expected, abs=2.01 * max(speeds) * delta)
    # the idle descent at the slot's airspeed less its descent (a climb: minus a negative descent)
    dtable = np.asarray(lim["descent_rate_table"], dtype=float)
    d_expected = min(np.interp(s, dtable[:, 0], dtable[:, 1]) for s in speeds) + climb
    assert m["descent_margin"] == pytest.approx(d_expected, abs=2.01 * max(speeds) * delta)
    lo, hi = lim["airspeed_envelope_mps"]
    assert m["slow_margin"] == pytest.approx(min(speeds) - lo, abs=1e-6)
    assert m["fast_margin"] == pytest.approx(hi - max(speeds), abs=1e-6)


def test_sigma_w_is_mil_hdbk_at_the_helix_mean_altitude(helix):
    from fwformation.backends.atmosphere import mil_turbulence

    data, m = helix
    gam = math.radians(data["reference"]["initial"]["euler_deg"][1])
    mean_alt = 300.0 + data["reference"]["v"] * math.sin(gam) * 80.0 / 2  # a constant climb from 300 m, 80 s
    sigma = mil_turbulence(mean_alt, "moderate", "von_karman").sigma_w_mps
    assert m["sigma_w"] == pytest.approx(sigma, rel=1e-3)
    assert m["climb_margin / sigma_w"] == pytest.approx(m["climb_margin"] / m["sigma_w"], rel=1e-12)
    assert m["power_margin / sigma_w"] == pytest.approx(min(m["climb_margin"], m["descent_margin"]) / m["sigma_w"])
    assert ep.formation_margins(data, "calm")["sigma_w"] == 0.0
    assert ep.formation_margins(data, "calm")["climb_margin / sigma_w"] is None


def test_correlations_rank_a_monotone_relation_and_skip_a_constant():
    rows = [{"error_m": math.exp(-c), "climb_margin": c, "slow_margin": 5.0, "fast_margin": -c * c,
             "sigma_w": 1.5, "climb_margin / sigma_w": None} for c in (0.3, 1.2, 0.8, 2.0, 1.6)]
    rows.append({**rows[0], "error_m": None})  # a fault: left out
    c = ep.correlations(rows)
    assert c["climb_margin"]["rho"] == pytest.approx(-1.0) and c["climb_margin"]["n"] == 5
    assert c["fast_margin"]["rho"] == pytest.approx(1.0)  # the error falls as -c^2 falls: the same ranks
    assert c["slow_margin"]["rho"] is None and c["climb_margin / sigma_w"]["n"] == 0


def _doc(path, rows, airframes="aerosonde,J3Cub", seed="3"):
    path.write_text(json.dumps({"args": {"airframes": airframes, "seed": seed, "duration": 80.0, "field": "coherent"},
                                "results": rows}))
    return str(path)


def _row(case, err, **kw):
    return {"airframe": "J3Cub", "weather": "moderate", "inner_loop": "energy", "case": case,
            "kind": "helix" if case % 2 == 0 else "sturn", "label": f"J3Cub-{case}", "status": "ok",
            "worst_rms_2nd_half_m": err, **kw}


def test_collect_draws_each_formation_again_from_its_seed(tmp_path):
    f = _doc(tmp_path / "a.json", [_row(0, 1.0), _row(1, 2.0, seed=7),
                                   _row(2, None, status="fault"), _row(3, None, status="infeasible"),
                                   {**_row(4, 0.5), "weather": "light"}])
    rows = ep.collect([f], "J3Cub", "moderate")
    assert [(r["seed"], r["case"], r["error_m"]) for r in rows] == [(3, 0, 1.0), (7, 1, 2.0), (3, 2, None)]
    # the J3Cub is AIRFRAMES' third: its formations are [seed, 2, case] whatever else the run flew
    again = ep.formation_margins(robustness.random_scenario([7, 2, 1], "J3Cub", "sturn", 80.0), "moderate")
    assert rows[1]["climb_margin"] == again["climb_margin"] and rows[1]["sigma_w"] == again["sigma_w"]
    with pytest.raises(ValueError, match="in an earlier file too"):
        ep.collect([f, f], "J3Cub", "moderate")


@pytest.mark.parametrize("text", ["not json", json.dumps({"results": []}), json.dumps([1, 2])])
def test_main_refuses_a_file_that_is_not_an_output_in_one_line(tmp_path, capsys, text):
    bad = tmp_path / "bad.json"
    bad.write_text(text)
    assert ep.main([str(bad), "--airframe", "J3Cub", "--weather", "moderate"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and len(err.strip().splitlines()) == 1 and err.startswith(f"error: {bad}: not a robustness")


def test_main_prints_the_correlations(tmp_path, capsys):
    f = _doc(tmp_path / "a.json", [_row(i, 0.1 * (i + 1)) for i in range(4)])
    assert ep.main([f, "--airframe", "J3Cub", "--weather", "moderate", "--json", str(tmp_path / "o.json")]) == 0
    out = capsys.readouterr().out
    assert out.startswith("J3Cub, moderate, energy: 4 formations\n")
    saved = json.loads((tmp_path / "o.json").read_text())
    assert len(saved["rows"]) == 4 and set(saved["correlations"]) == set(ep.PREDICTORS)
    assert ep.main([f, "--airframe", "c172p", "--weather", "moderate"]) == 2
    assert "no c172p formation" in capsys.readouterr().err


def test_split_gives_each_side_the_benchmarks_statistics():
    # 30 formations at or above the line with errors 0.05..1.5 m, 5 below with 2..6 m and a fault
    rows = [{"status": "ok", "error_m": 0.05 * (i + 1), "time_to_1m_s": 5.0, "case": i, "climb_margin / sigma_w": 2.0}
            for i in range(30)]
    rows += [{"status": "ok", "error_m": 2.0 + i, "time_to_1m_s": 9.0, "case": 30 + i, "climb_margin / sigma_w": 1.0}
             for i in range(5)]
    rows.append({"status": "fault", "error_m": None, "time_to_1m_s": None, "case": 40, "climb_margin / sigma_w": 0.5})
    rows.append({"status": "ok", "error_m": 0.1, "time_to_1m_s": 1.0, "case": 41, "climb_margin / sigma_w": None})
    s = ep.split(rows, "climb_margin / sigma_w", 1.5, "moderate")
    hi, lo = s["at or above"], s["below"]
    assert hi["runs"] == 30 and lo["runs"] == 6 and lo["faults"] == 1
    # at 30 cases the p90's 95 % upper bound is the largest (1 - 0.9^30 = 0.958): 1.5 m, the goal itself
    assert hi["p90_upper_m"] == pytest.approx(1.5) and hi["max_m"] == pytest.approx(1.5)
    assert hi["goal"] == "p90 <= 1.5 m: **holds**; max <= 3 m: met"
    assert lo["goal"].startswith("p90 <= 1.5 m: **fails** (1 fault)")


def test_split_refuses_an_unknown_predictor_or_a_bad_value(capsys, tmp_path):
    f = _doc(tmp_path / "a.json", [_row(0, 1.0)])
    for bad in ("nope=1", "climb_margin", "climb_margin=x", "climb_margin=nan"):
        with pytest.raises(SystemExit) as e:
            ep.main([f, "--airframe", "J3Cub", "--weather", "moderate", "--split", bad])
        assert e.value.code == 2
        assert "argument --split" in capsys.readouterr().err
