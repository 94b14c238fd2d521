"""The airframe envelope as controller limits, and `check --backend jsbsim`'s margins (issue 14, part 1)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from helpers import run_cli, write

from fwformation.config.scenario import load_scenario
from fwformation.formation.controller import FormationController
from fwformation.formation.envelope import (climb_rate_limit, envelope_controller_limits, turn_acceleration_limit,
                                            with_envelope_limits)
from fwformation.formation.ideal import check_scenario, envelope_check, initial_configurations

G = 9.80665
AERO = {"max_bank_rad": math.radians(35), "max_load_factor": 2.0, "airspeed_envelope_mps": [18.0, 38.0],
        "max_climb_rate_mps": 5.0, "max_descent_rate_mps": 4.0}
NEAR_STALL = Path(__file__).resolve().parents[2] / "tools" / "cases" / "near_stall.yaml"

ONE = """\
name: one
duration: 20.0
dt: 0.05
reference:
  v: 24.0
  omega: [0.0, 0.0, {r}]
  initial: {{position: [0, 0, -200], euler_deg: [0, {theta}, 0]}}
controller: {{kp: 0.5, ka: 0.3}}
limits:
  leader:   {{alpha: 1.0, v: [20, 30]}}
  follower: {{alpha: {alpha}, v: [10, 50]}}
agents:
  - {{id: L, parents: []}}
  - {{id: F1, parents: [L], offset: [-20, -20, 0], initial_error: {{position: [30, -40, 10]}}}}
"""


def _scn(tmp_path, r=0.0, theta=0.0, alpha=5.0):
    return load_scenario(write(tmp_path, ONE.format(r=r, theta=theta, alpha=alpha)))


def test_turn_acceleration_is_the_level_turn_at_the_bank_limit():
    # tan(35 deg) = 0.700 < sqrt(2^2 - 1) = 1.73: the bank binds
    assert turn_acceleration_limit(AERO) == pytest.approx(G * math.tan(math.radians(35)), rel=1e-12)
    # a load-factor limit of 1.2 binds before a 60 deg bank: sqrt(1.44 - 1) = 0.663 < tan 60 = 1.73
    assert turn_acceleration_limit({"max_bank_rad": math.radians(60), "max_load_factor": 1.2}) == pytest.approx(G * math.sqrt(0.44))
    assert turn_acceleration_limit({}) == math.inf


def test_climb_rate_limit_interpolates_a_table_or_holds_the_constant():
    assert climb_rate_limit(AERO, [18.0, 30.0]).tolist() == [5.0, 5.0]
    lim = {"climb_rate_table": [[20.0, 2.0], [30.0, 4.0]]}
    assert climb_rate_limit(lim, [15.0, 25.0, 35.0]) == pytest.approx([2.0, 3.0, 4.0])


def test_controller_limits_are_the_envelope_unless_the_scenario_narrows_them(tmp_path):
    scn = _scn(tmp_path, r=0.05)
    v_req = [a.v_required_mps for a in check_scenario(scn).agents]
    lims = envelope_controller_limits(scn, lambda k: AERO)
    # the leader's own range [20, 30] and alpha 1.0: the speed stays, the turn rate is the bank limit's at 24 m/s
    a_max = G * math.tan(math.radians(35))
    assert (lims[0].v_min_mps, lims[0].v_max_mps) == (20.0, 30.0)
    assert lims[0].alpha_radps == pytest.approx(a_max / 24.0, rel=1e-9)
    # the follower's [10, 50] is wider than the envelope: the envelope's [18, 38]; alpha at its slot's speed
    assert (lims[1].v_min_mps, lims[1].v_max_mps) == (18.0, 38.0)
    assert lims[1].alpha_radps == pytest.approx(a_max / v_req[1][1], rel=1e-9)
    # a narrower scenario alpha is kept
    narrow = envelope_controller_limits(_scn(tmp_path, r=0.05, alpha=0.1), lambda k: AERO)
    assert narrow[1].alpha_radps == 0.1
    # a virtual root (no airframe) keeps the scenario's
    assert envelope_controller_limits(scn, lambda k: None if k == 0 else AERO)[0] == scn.limits_of(0)


def test_the_controller_built_from_the_narrowed_scenario_saturates_at_the_bank_limit_turn_rate(tmp_path):
    scn = _scn(tmp_path)  # follower 50 m off its slot, alpha 5 rad/s in the scenario
    narrowed = with_envelope_limits(scn, lambda k: AERO)
    g = initial_configurations(scn)
    out_wide = FormationController(scn).step(scn.reference.g0, scn.reference.twist(0.0), g)
    out = FormationController(narrowed).step(scn.reference.g0, scn.reference.twist(0.0), g)
    alpha = narrowed.limits_of(1).alpha_radps
    assert np.linalg.norm(out_wide.cmd[1, :3]) > 1.2 * alpha  # the scenario's limits let it turn harder ...
    assert np.linalg.norm(out.cmd[1, :3]) == pytest.approx(alpha, rel=1e-12)  # ... the airframe's do not
    assert out.active[1]
    assert 18.0 <= out.cmd[1, 3] <= 38.0


def _margins(scn, lim=AERO):
    return envelope_check(scn, check_scenario(scn), lambda k: lim)


def test_bank_margin_warns_beyond_80_percent_and_fails_beyond_the_limit(tmp_path):
    # a level turn at 24 m/s: tan(bank) = V r / g
    r_warn = G * math.tan(math.radians(0.85 * 35)) / 24.0
    rep = _margins(_scn(tmp_path, r=r_warn))
    lead = rep.agents[0]
    assert lead.feasible and any("bank 29.8 deg is beyond 80 % of the 35 deg limit (85 %)" in w for w in lead.warnings), lead.warnings
    r_ok = G * math.tan(math.radians(0.7 * 35)) / 24.0
    assert not any("bank" in w for w in _margins(_scn(tmp_path, r=r_ok)).agents[0].warnings)
    r_bad = G * math.tan(math.radians(1.05 * 35)) / 24.0
    bad = _margins(_scn(tmp_path, r=r_bad)).agents[0]
    assert any("bank 37 deg beyond 35 deg" in p for p in bad.problems)
    assert not any("bank" in w for w in bad.warnings)  # infeasible, not a thin margin


def test_climb_margin_warns_beyond_80_percent_of_full_power(tmp_path):
    theta = math.degrees(math.asin(4.2 / 24.0))  # a straight climb at 4.2 m/s: 84 % of 5 m/s
    lead = _margins(_scn(tmp_path, theta=theta)).agents[0]
    assert lead.feasible
    assert any("climb rate 4.20 m/s is beyond 80 % of the 5 m/s full power gives at 24.0 m/s (84 %)" in w for w in lead.warnings)
    theta = math.degrees(math.asin(5.3 / 24.0))
    assert any("climb rate 5.3 m/s above" in p for p in _margins(_scn(tmp_path, theta=theta)).agents[0].problems)
    # with a measured table the limit is the one at that airspeed: 24 m/s -> 4.6 m/s, 4.2 is 91 %
    table = dict(AERO, climb_rate_table=[[20.0, 5.0], [30.0, 4.0]])
    theta = math.degrees(math.asin(4.2 / 24.0))
    assert any("(91 %)" in w for w in _margins(_scn(tmp_path, theta=theta), table).agents[0].warnings)


def test_speed_margin_on_the_near_stall_case_and_with_wind(tmp_path):
    scn = load_scenario(NEAR_STALL)
    rep = _margins(scn)
    f4 = rep.agents[4]
    assert f4.feasible and rep.feasible
    assert f4.warnings == [f4.warnings[0]] and "speed 18.20 m/s is within 5 % of the envelope's minimum 18 m/s (1.1 % above it)" in f4.warnings[0]
    assert not any(a.warnings for a in rep.agents[:4])
    # a steady 2 m/s wind: on the circle the slot meets it as a tailwind, its airspeed is below the envelope; the
    # problem names the worst point, the slot heading downwind: 18.20 - 2 = 16.2 m/s (not the first sample below 18)
    import dataclasses

    s = dataclasses.replace(scn, environment=dataclasses.replace(scn.environment, wind_ned_mps=(2.0, 0.0, 0.0)))
    a = _margins(s).agents[4]
    assert any("airspeed 16.2 m/s below the airframe's 18 m/s" in p for p in a.problems), a.problems
    s3 = dataclasses.replace(scn, environment=dataclasses.replace(scn.environment, wind_ned_mps=(0.0, 3.0, 0.0)))
    assert any("airspeed 15.2 m/s below the airframe's 18 m/s" in p for p in _margins(s3).agents[4].problems)
    # ... and the other slots only come closer to the edge: F2 (20.3 m/s) then needs 18.29 m/s of airspeed
    assert any("airspeed 18.29 m/s is within 5 %" in w for w in _margins(s).agents[2].warnings), _margins(s).agents[2].warnings


def test_check_cli_prints_the_margin_and_the_controller_limits(capsys):
    code, out, err = run_cli(capsys, "check", str(NEAR_STALL), "--backend", "jsbsim")
    assert code == 0, err
    assert "WARNING: 6-DOF margin: speed 18.20 m/s is within 5 % of the envelope's minimum 18 m/s" in out
    assert "6-DOF controller limits (airframe envelope): |w|<=" in out
    assert "(1 thin margin: see WARNING)" in out
    code, out, _ = run_cli(capsys, "check", str(NEAR_STALL), "--backend", "jsbsim", "--json")
    import json

    rep = json.loads(out)
    assert code == 0 and rep["agents"][4]["warnings"] and rep["agents"][4]["envelope_limits"][1] == 18.0


def test_a_speed_just_beyond_the_envelope_never_reads_as_the_bound_itself():
    from fwformation.formation.ideal import _beyond_text

    assert _beyond_text(16.3, 18.0) == "16.3"
    assert _beyond_text(17.97, 18.0) == "17.97"  # "18.0 m/s below the airframe's 18 m/s" was what check said
    assert _beyond_text(38.004, 38.0) == "38.004"
    assert _beyond_text(17.99999, 18.0) == "17.99999"


def test_power_margins_are_the_tables_less_the_slots_climb(tmp_path):
    # a straight climb at 24 m/s, path angle asin(4.2 / 24): every slot climbs 4.2 m/s; with a constant 5 m/s
    # full-power climb and 4 m/s idle descent the margins are 5 - 4.2 and 4 + 4.2
    theta = math.degrees(math.asin(4.2 / 24.0))
    rep = _margins(_scn(tmp_path, theta=theta))
    for a in rep.agents:
        assert a.climb_margin_mps == pytest.approx(0.8, abs=1e-9) and a.descent_margin_mps == pytest.approx(8.2, abs=1e-9)
    # with a climb table the margin is the table at the slot's airspeed: 24 m/s on [20, 2] .. [30, 4] gives 2.8
    table = {**AERO, "climb_rate_table": [[20.0, 2.0], [30.0, 4.0]]}
    level = _margins(_scn(tmp_path), table)
    assert level.agents[0].climb_margin_mps == pytest.approx(2.8, abs=1e-9)
    assert level.to_dict()["agents"][0]["climb_margin_mps"] == level.agents[0].climb_margin_mps


def test_check_cli_gives_the_margins_in_the_turbulences_units(capsys, tmp_path):
    from fwformation.backends.atmosphere import mil_turbulence

    assert "environment:" not in NEAR_STALL.read_text()
    path = write(tmp_path, NEAR_STALL.read_text() + "\nenvironment: {turbulence: moderate}\n")
    code, out, err = run_cli(capsys, "check", str(path), "--backend", "jsbsim")
    assert code == 0, err
    head = next(x for x in out.splitlines() if x.startswith("turbulence: moderate"))
    h = float(head.split("mean altitude ")[1].split(" m")[0])
    sw = mil_turbulence(h, "moderate").sigma_w_mps
    assert f"sigma_w {sw:.2f} m/s" in head
    lines = [x for x in out.splitlines() if "6-DOF power margins" in x]
    assert lines
    for x in lines:
        cm = float(x.split("climb ")[1].split(" m/s")[0])
        ratio = float(x.split("climb ")[1].split("(")[1].split(" sigma_w")[0])
        assert ratio == pytest.approx(cm / sw, abs=0.01)  # both printed to two decimals
    # calm: the margins, and no turbulence line
    code, out, _ = run_cli(capsys, "check", str(NEAR_STALL), "--backend", "jsbsim")
    assert "6-DOF power margins" in out and "sigma_w" not in out and "turbulence:" not in out


@pytest.mark.parametrize("climb, warned", [(4.2, True), (2.735, True), (2.635, False), (0.0, False)])
def test_in_turbulence_a_climb_margin_below_1_5_sigma_w_is_a_warning(tmp_path, climb, warned):
    from fwformation.backends.jsbsim.airframe import gust_margin_warnings

    # below 1000 ft MIL-F-8785C's vertical RMS is 0.1 W20, W20 = 30 kt in moderate turbulence: 1.5433 m/s at any
    # height, so the line is 1.5 x 1.5433 = 2.315 m/s of margin; the slots' full-power climb is 5 m/s (AERO)
    sw = 0.1 * 30.0 * 1852.0 / 3600.0
    theta = math.degrees(math.asin(climb / 24.0))
    text = ONE.format(r=0.0, theta=theta, alpha=5.0)
    scn = load_scenario(write(tmp_path, text + "environment: {turbulence: moderate}\n", name="t.yaml"))
    rep = _margins(scn)
    gust_margin_warnings(scn, rep)
    for a in rep.agents:
        gust = [w for w in a.warnings if "sigma_w" in w]
        assert len(gust) == int(warned), a.warnings
        if warned:
            assert f"climb margin {5.0 - climb:.2f} m/s is {(5.0 - climb) / sw:.2f} sigma_w" in gust[0]
            assert f"({sw:.2f} m/s, moderate turbulence at" in gust[0]
    calm = _margins(_scn(tmp_path, theta=theta))
    gust_margin_warnings(_scn(tmp_path, theta=theta), calm)
    assert not any("sigma_w" in w for a in calm.agents for w in a.warnings)


def test_an_infeasible_climb_gets_no_gust_warning_on_top(tmp_path):
    from fwformation.backends.jsbsim.airframe import gust_margin_warnings

    theta = math.degrees(math.asin(5.5 / 24.0))  # beyond the 5 m/s full power gives
    scn = load_scenario(write(tmp_path, ONE.format(r=0.0, theta=theta, alpha=5.0)
                              + "environment: {turbulence: moderate}\n", name="t.yaml"))
    rep = _margins(scn)
    gust_margin_warnings(scn, rep)
    assert all(a.problems and not any("sigma_w" in w for w in a.warnings) for a in rep.agents)


@pytest.mark.parametrize("descent, warned", [(2.0, True), (1.735, True), (1.635, False)])
def test_in_turbulence_a_descent_margin_below_1_5_sigma_w_is_a_warning(tmp_path, descent, warned):
    from fwformation.backends.jsbsim.airframe import gust_margin_warnings

    # the slots' idle descent is 4 m/s (AERO): a descent of d leaves 4 - d, against the line 1.5 x 1.5433 = 2.315 m/s
    sw = 0.1 * 30.0 * 1852.0 / 3600.0
    theta = -math.degrees(math.asin(descent / 24.0))
    text = ONE.format(r=0.0, theta=theta, alpha=5.0).replace("position: [0, 0, -200]", "position: [0, 0, -300]")
    scn = load_scenario(write(tmp_path, text + "environment: {turbulence: moderate}\n", name="t.yaml"))
    rep = _margins(scn)
    ids = gust_margin_warnings(scn, rep)
    assert ids == ([a.id for a in rep.agents] if warned else [])
    for a in rep.agents:
        gust = [w for w in a.warnings if "sigma_w" in w]
        assert len(gust) == int(warned), a.warnings
        if warned:
            m = 4.0 - descent
            assert gust[0].startswith(f"6-DOF margin: descent margin {m:.2f} m/s is {m / sw:.2f} sigma_w")
            assert f"an updraft of {m / sw:.2f} RMS takes it all" in gust[0]


def test_check_cli_warns_of_a_thin_gust_margin_with_the_printed_numbers(capsys, tmp_path):
    import yaml

    import robustness

    # round 6's 4.52 m J3Cub formation in moderate turbulence: every slot's climb margin is below 1.5 sigma_w
    data = robustness.random_scenario([5, 2, 4], "J3Cub", "helix", 80.0)
    data["environment"] = {"turbulence": "moderate"}
    path = write(tmp_path, yaml.safe_dump(data, sort_keys=False), name="s5c4.yaml")
    code, out, err = run_cli(capsys, "check", str(path), "--backend", "jsbsim")
    assert code == 0, err
    sw = float(out.split("sigma_w ")[1].split(" m/s")[0])
    lines = out.splitlines()
    warned = 0
    for i, x in enumerate(lines):
        if "6-DOF power margins" in x:
            cm = float(x.split("climb ")[1].split(" m/s")[0])
            below = cm < 1.5 * sw - 0.01  # both printed to two decimals: keep clear of the line
            gust = [w for w in lines[i + 1:i + 4] if "WARNING" in w and "sigma_w, less than 1.5" in w]
            if below:
                assert gust and f"climb margin {cm:.2f} m/s is " in gust[0], lines[i:i + 4]
                ratio = float(gust[0].split(f"climb margin {cm:.2f} m/s is ")[1].split(" sigma_w")[0])
                assert ratio == pytest.approx(cm / sw, abs=0.01)  # each printed to two decimals
                warned += 1
    assert warned >= 5 and f"({warned} thin margins: see WARNING)" in out
