"""Flight control across the envelope (issue 14): envelope limits in 6-DOF runs, the energy loop, the tuner."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fwformation.backends import get_backend
from fwformation.backends.jsbsim.airframe import find_airframe
from fwformation.config.scenario import load_scenario
from fwformation.formation.envelope import turn_acceleration_limit
from fwformation.formation.ideal import check_scenario
from fwformation.sim.loop import simulate

from helpers import THREE, write

pytestmark = pytest.mark.jsbsim


def test_jsbsim_run_saturates_the_commands_to_the_airframe_envelope(tmp_path):
    # the scenario lets the followers turn at 5 rad/s and fly 5..60 m/s; 20 m off their slots they would ask for it
    text = (THREE.replace("follower: {alpha: 0.5, v: [19, 29]}", "follower: {alpha: 5.0, v: [5, 60]}")
            .replace("position: [4, -3, 2]}", "position: [15, -12, 2], euler_deg: [0, 0, 45]}")
            .replace("position: [-3, 4, -2]}", "position: [-3, 4, -2], euler_deg: [0, 0, -45]}").replace("duration: 20.0", "duration: 3.0"))
    scn = load_scenario(write(tmp_path, text))
    rec = simulate(scn, get_backend("jsbsim"))
    assert rec.status == "ok", rec.message
    lim = find_airframe("aerosonde").limits
    v_req = check_scenario(scn).agents
    for k in (1, 2):
        alpha = turn_acceleration_limit(lim) / v_req[k].v_required_mps[1]
        w = np.linalg.norm(rec.cmd[:, k, :3], axis=1)
        assert w.max() == pytest.approx(alpha, rel=1e-9)  # saturated, at the bank limit's turn rate
        assert rec.active[:, k].any()
        assert rec.cmd[:, k, 3].min() >= 18.0 and rec.cmd[:, k, 3].max() <= 38.0  # the envelope, not [5, 60]
    # the kinematic backend keeps the scenario's own limits
    kin = simulate(scn, get_backend("kinematic"))
    assert np.linalg.norm(kin.cmd[:, 1, :3], axis=1).max() > 1.5 * turn_acceleration_limit(lim) / v_req[1].v_required_mps[1]


# ----------------------------------------------------------------- the energy loop on JSBSim
def _one(monkeypatch, v0, aircraft="aerosonde", **data):
    """One aircraft on the energy loop, trimmed at v0, straight and level; ``data`` patches its airframe sections."""
    from fwformation.backends.jsbsim import backend as B
    from fwformation.backends.jsbsim.backend import JSBSimBackend
    from fwformation.config.scenario import parse_scenario
    from fwformation.formation.ideal import initial_configurations

    if data:
        def patched(name):
            af = find_airframe(name)
            for section, values in data.items():
                af.data[section].update(values)
            return af

        monkeypatch.setattr(B, "find_airframe", patched)
    d = {"name": "one", "duration": 10.0, "dt": 0.01,
         "reference": {"v": v0, "omega": [0, 0, 0], "initial": {"position": [0, 0, -300]}},
         "backend": {"fdm_hz": 100, "aircraft": aircraft, "inner_loop": "energy"}, "agents": [{"id": "L", "parents": []}]}
    scn = parse_scenario(d, "one")
    be = JSBSimBackend()
    be.start(scn, initial_configurations(scn))
    return be


def test_energy_loop_speed_step_matches_its_linearisation_on_the_identified_engine(monkeypatch):
    """A 2 m/s speed step at 22 m/s: the 63 % time of the 6-DOF response against the loop's linear
    closed form on the engine identified on the same model (thrust per throttle, lag, drag slope)."""
    from scipy.integrate import solve_ivp

    from fwformation.backends.jsbsim import identify
    from fwformation.backends.jsbsim.energy import energy_gains

    af = find_airframe("aerosonde")
    eng = identify.thrust_response(af, 22.0)
    pts, _ = identify.trim_sweep(af, [20.0, 24.0])
    drag_slope = (pts[1].thrust_N - pts[0].thrust_N) / 4.0
    m = identify.mass_kg(af)
    g = energy_gains(af.data)
    tau = eng["t63_s"]
    G = 9.80665

    def f(_t, x):
        dv, dT, integ = x
        vdot = (dT - drag_slope * dv) / m
        e_dem = g["v_bw"] * (2.0 - dv) / G
        e = e_dem - vdot / G
        return [vdot, (eng["thrust_per_throttle_N"] * (g["te_ff"] * e_dem + g["te_kp"] * e + g["te_ki"] * integ) - dT) / tau, e]

    ts = np.arange(1, 801) * 0.01
    lin = solve_ivp(f, (0, 8.0), [0.0, 0.0, 0.0], t_eval=ts, rtol=1e-9).y[0]
    be = _one(monkeypatch, 22.0)
    cmd = np.zeros((1, 6))
    cmd[0, 3] = 24.0
    v = np.empty(len(ts))
    for k in range(len(ts)):
        be.step(cmd)
        v[k] = np.linalg.norm(be._v_ned()[0]) - 22.0
    t63 = ts[np.argmax(v >= 2.0 * (1 - math.exp(-1)))]
    t63_lin = ts[np.argmax(lin >= 2.0 * (1 - math.exp(-1)))]
    assert t63 == pytest.approx(t63_lin, rel=0.3), (t63, t63_lin)
    assert v.max() < 2.0 * 1.2 and abs(v[-1] - 2.0) < 0.1  # no large overshoot, on the command at 8 s
    assert t63 < 2.0 / g["v_bw"]  # within twice the design time constant, the engine lag included


def test_alpha_limiter_holds_the_operating_alpha_in_a_slow_hard_turn(monkeypatch):
    """At 18.5 m/s with the bank limit opened to 45 deg, a turn of 0.5 rad/s asks for more lift than the
    operating alpha gives (a level 45 deg turn needs 1.41 g): alpha rises to the limit and stays there;
    with the limit moved away the same command goes past it."""
    a_max = find_airframe("aerosonde").limits["alpha_max_rad"]

    def fly(**limits):
        be = _one(monkeypatch, 18.5, limits={"max_bank_rad": math.radians(45), **limits})
        cmd = np.zeros((1, 6))
        cmd[0, 2], cmd[0, 3] = 0.5, 18.5
        alpha = np.empty(500)
        for k in range(500):
            be.step(cmd)
            alpha[k] = be.raw[0, 13]
        return alpha

    alpha = fly()
    assert alpha.max() < a_max + 0.005
    assert alpha[-250:] == pytest.approx(a_max, abs=0.003)
    free = fly(alpha_max_rad=0.4)
    assert free.max() > a_max + 0.02


def test_table1_6dof_is_feasible_on_the_aerosonde_with_no_thin_margin(capsys):
    from helpers import run_cli

    code, out, err = run_cli(capsys, "check", "paper_10_table1_6dof", "--backend", "jsbsim")
    assert code == 0, out + err
    assert "WARNING" not in out and "INFEASIBLE" not in out
    code, out, _ = run_cli(capsys, "check", "paper_10_table1", "--backend", "jsbsim")
    assert code == 1 and "INFEASIBLE: 6-DOF" in out  # Table I as printed cannot be flown


@pytest.mark.slow
def test_table1_6dof_every_follower_within_0_3_m_over_the_second_half(capsys, tmp_path):
    import json

    from helpers import run_cli

    code, out, err = run_cli(capsys, "run", "paper_10_table1_6dof", "--backend", "both", "--out", tmp_path, "--no-plots")
    assert code == 0, err
    s = json.loads((tmp_path / "summary.json").read_text())
    six = {k: v["pos_err_rms_2nd_half_m"] for k, v in s["backends"]["jsbsim"]["followers"].items()}
    assert len(six) == 9 and max(six.values()) < 0.3, six
    assert set(s["comparison"]["followers"]) == set(six)


def test_the_roots_power_reserve_is_in_effect_in_6dof(monkeypatch):
    """A chain L -> F on the JSBSim Aerosonde with ``energy.power_reserve 0.4``, both asked for 10 m/s more:
    the root (share 1) holds its throttle at ``1 - 0.4 (1 - t(V_a))`` (``t`` the level trim throttle at its
    present airspeed, the airframe's trims through its own start), the leaf (share 0) at full power."""
    from fwformation.backends.jsbsim import backend as B
    from fwformation.backends.jsbsim.backend import JSBSimBackend
    from fwformation.backends.jsbsim.energy import LIMITS, N_TABLE, _table
    from fwformation.config.scenario import parse_scenario
    from fwformation.constants import FT_M
    from fwformation.formation.ideal import initial_configurations

    def patched(name):
        af = find_airframe(name)
        af.data["energy"] = dict(af.data.get("energy") or {}, power_reserve=0.4)
        return af

    monkeypatch.setattr(B, "find_airframe", patched)
    d = {"name": "chain", "duration": 10.0, "dt": 0.01,
         "reference": {"v": 22.0, "omega": [0, 0, 0], "initial": {"position": [0, 0, -300]}},
         "backend": {"fdm_hz": 100, "aircraft": "aerosonde", "inner_loop": "energy"},
         "agents": [{"id": "L", "parents": []}, {"id": "F", "parents": ["L"], "offset": [-20, 20, 0]}]}
    scn = parse_scenario(d, "chain")
    be = JSBSimBackend()
    be.start(scn, initial_configurations(scn))
    assert be.autopilot.lims[:, LIMITS.index("dag_share")].tolist() == [1.0, 0.0]  # the root, a leaf
    cmd = np.zeros((2, 6))
    cmd[:, 3] = 32.0
    thr, lim = [], []
    kt, ko = 6 + 4 * N_TABLE, LIMITS.index("thr_offset")
    for k in range(200):
        be.step(cmd)
        if k >= 100:  # after 1 s: held at the stops
            va = be.raw[0, 12] * FT_M
            t = min(max(_table(be.autopilot.lims, 0, kt, va) + be.autopilot.lims[0, ko], 0.0), 1.0)
            thr.append(be.surf[:, 3].copy())
            lim.append(1.0 - 0.4 * (1.0 - t))
    thr, lim = np.array(thr), np.array(lim)
    assert np.all(lim < 0.8)
    # the root's throttle is what the rule gives at the airspeed read before the inner loop's last step (to 1e-3:
    # the airspeed changes by a few mm/s within a control step); the leaf has all of its power
    assert thr[:, 0] == pytest.approx(lim, abs=2e-3)
    assert np.all(thr[:, 1] == 1.0)
