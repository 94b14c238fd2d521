"""The atmosphere in the JSBSim co-simulation, the CLI, sweeps and ``fwformation vehicle`` (issue 15)."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

import jsbsim  # noqa: E402,F401  - a required dependency

from fwformation.analysis.windplot import gust_statistics, theory_correlation  # noqa: E402
from fwformation.backends.atmosphere import build_atmosphere, field_parameters  # noqa: E402
from fwformation.backends.jsbsim.airframe import FT, find_airframe  # noqa: E402
from fwformation.backends.jsbsim.backend import JSBSimBackend  # noqa: E402
from fwformation.config.scenario import load_scenario  # noqa: E402
from fwformation.formation.ideal import initial_configurations  # noqa: E402
from fwformation.sim import loop as sim  # noqa: E402

from helpers import THREE, run_cli, write  # noqa: E402

pytestmark = pytest.mark.jsbsim


def _both(scn):
    """The same run through simulate's generic loop and through the fast lane (which must be taken)."""
    generic = sim.simulate(scn, JSBSimBackend(), lane=False)
    backend = JSBSimBackend()
    laned = sim.simulate(scn, backend)
    assert getattr(backend, "lane_times", None), "the lane was not taken"
    return generic, laned


def _identical(a, b):
    assert (a.status, a.message, a.fault_agent, a.n_rows) == (b.status, b.message, b.fault_agent, b.n_rows)
    for name in ("t", "g", "cmd", "active", "pos_err_m", "att_err_rad"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert list(a.extras) == list(b.extras)
    for name in a.extras:
        assert np.array_equal(a.extras[name], b.extras[name], equal_nan=True), name

TURB = THREE + "environment: {turbulence: moderate}\n"
WINDY = THREE + "environment: {turbulence: light, wind_ned: [1.0, 4.0, 0.0], shear: log}\n"
HIGH = TURB.replace("position: [0, 0, -120]", "position: [0, 0, -600]")
SLOT = """\
name: one-slot
duration: 2.0
dt: 0.01
reference:
  v: 24.0
  omega: [0.0, 0.0, 0.02]
  initial: {position: [0, 0, -300], euler_deg: [0, 0, 0]}
controller: {kp: 0.5, ka: 0.3}
limits:
  leader:   {alpha: 0.09, v: [23.5, 24.5]}
  follower: {alpha: 0.5, v: [19, 29]}
backend: {fdm_hz: 100, aircraft: aerosonde, inner_loop: path}
environment: {turbulence: moderate, turbulence_field: FIELD}
agents:
  - {id: L, parents: []}
  - {id: F1, parents: [L], offset: [-20, -20, 0]}
  - {id: F2, parents: [L], offset: [-20, -20, 0]}
"""


def _wind(rec):
    return np.stack([rec.extras[c] for c in ("wind_n", "wind_e", "wind_d")], axis=-1)


@pytest.mark.parametrize("text", [TURB, WINDY, TURB.replace("fdm_hz: 100,", "fdm_hz: 150,")],
                         ids=["moderate", "light-wind-shear", "k3"])
def test_lane_and_generic_loop_fly_the_same_turbulence_bit_for_bit(tmp_path, text):
    scn = load_scenario(write(tmp_path, text)).with_duration(1.0)
    a, b = _both(scn)
    assert a.status == "ok"
    assert np.std(_wind(a)[1:, 1, 0]) > 0.01  # there is turbulence
    _identical(a, b)


def test_recorded_wind_is_the_field_at_the_aircraft(tmp_path):
    """Each row's wind is the atmosphere's wind at the aircraft's recorded position and time (rebuilt
    independently from the scenario and its seed), and it is what JSBSim flies the next FDM step in
    (its total wind one step later)."""
    scn = load_scenario(write(tmp_path, WINDY.replace("dt: 0.02", "dt: 0.01"))).with_duration(1.0)
    seen = []
    orig = JSBSimBackend._read

    def spy(self):
        orig(self)
        seen.append([[f[f"atmosphere/total-wind-{c}-fps"] * FT for c in ("north", "east", "down")] for f in self.fdms])

    JSBSimBackend._read = spy
    try:
        rec = sim.simulate(scn, JSBSimBackend(direct_io=False))  # the bindings' path: _read after every step
    finally:
        JSBSimBackend._read = orig
    assert rec.status == "ok"
    atm = build_atmosphere(scn)
    got = _wind(rec)
    p = rec.g[:, :, :3, 3]
    t = np.repeat(rec.t, p.shape[1])
    want = atm.wind(p.reshape(-1, 3), t).reshape(p.shape)
    assert np.allclose(got, want, atol=1e-9, rtol=0)
    flown = np.array(seen)[1:]  # after each FDM step: JSBSim's total wind of that step
    assert np.allclose(flown, got[:-1], atol=1e-9, rtol=0)
    assert np.max(np.abs(want - atm.mean_wind(p.reshape(-1, 3)).reshape(p.shape))) > 0.3  # gusts, not just the mean


def test_two_aircraft_in_one_slot_see_the_same_wind(tmp_path):
    coh = sim.simulate(load_scenario(write(tmp_path, SLOT.replace("FIELD", "coherent"))), JSBSimBackend())
    assert coh.status == "ok"
    w = _wind(coh)
    assert np.array_equal(w[:, 1], w[:, 2]) and np.array_equal(coh.g[:, 1], coh.g[:, 2])
    assert np.std(w[1:, 1, 1]) > 0.05
    # JSBSim's own turbulence: one generator per aircraft, so the same slot feels different air
    own = sim.simulate(load_scenario(write(tmp_path, SLOT.replace("FIELD", "jsbsim"))), JSBSimBackend())
    assert own.status == "ok"
    w = _wind(own)
    assert np.max(np.abs(w[1:, 1] - w[1:, 2])) > 0.1


def test_followers_25_m_apart_correlate_as_the_spectrum_says(tmp_path):
    """At 600 m, moderate (von Karman, L = 750-762 m there): the followers' zero-mean gust correlation with
    the root's, pooled over 5 seeds of 8 s, within 0.05 of R_ii(r) / sigma^2 = g(r) + (f(r) - g(r))
    (r_i / r)^2 at their separation (about 0.9). One 8 s record of one realisation scatters by about
    0.05-0.1 (its few large eddies); the pool of five by under half that. The root holds the scenario's
    reference (``leader_air: none``): the paths the field is sampled on are the ones this pool was drawn on."""
    text = HIGH.replace("inner_loop: path}", "inner_loop: path, leader_air: none}")
    assert text != HIGH
    base = load_scenario(write(tmp_path, text)).with_duration(8.0)
    params = field_parameters(base)
    assert 740 < params.scale_h_m < 763
    num = {a: np.zeros(3) for a in ("F1", "F2")}
    den = {a: np.zeros(3) for a in ("F1", "F2")}
    want = {a: [] for a in ("F1", "F2")}
    for seed in range(5):
        scn = base.with_seed(seed)
        rec = sim.simulate(scn, JSBSimBackend())
        assert rec.status == "ok"
        w = _wind(rec)[1:]  # no mean wind here: the wind is the gust
        p = rec.g[1:, :, :3, 3]
        for k, aid in ((1, "F1"), (2, "F2")):
            num[aid] += np.sum(w[:, 0] * w[:, k], axis=0)
            den[aid] += np.sqrt(np.sum(w[:, 0] ** 2, axis=0) * np.sum(w[:, k] ** 2, axis=0))
            d = p[:, k] - p[:, 0]
            r = np.linalg.norm(d, axis=1)
            f, g = theory_correlation(r, params.scale_h_m)
            want[aid].append(np.mean(g[:, None] + (f - g)[:, None] * (d / r[:, None]) ** 2, axis=0))
    for aid in ("F1", "F2"):
        rho, th = num[aid] / den[aid], np.mean(want[aid], axis=0)
        assert np.all(np.abs(rho - th) < 0.05), (aid, rho, th)
        assert np.all((0.8 < th) & (th < 0.95))


def test_jsbsim_field_is_seeded_per_aircraft_and_reproducible(tmp_path):
    text = TURB.replace("{turbulence: moderate}", "{turbulence: moderate, turbulence_field: jsbsim}")
    scn = load_scenario(write(tmp_path, text)).with_duration(0.6)
    b = JSBSimBackend()
    b.start(scn, initial_configurations(scn))
    seeds = [int(f["atmosphere/randomseed"]) for f in b.fdms]
    assert int(b.fdms[0]["atmosphere/turb-type"]) == 3 and len(set(seeds)) == 3
    assert not b.atm_on  # JSBSim's own field: nothing of ours to write per step
    b.close()
    a1, a2 = sim.simulate(scn, JSBSimBackend()), sim.simulate(scn, JSBSimBackend())
    c = sim.simulate(scn.with_seed(1), JSBSimBackend())
    assert np.array_equal(_wind(a1), _wind(a2)) and np.array_equal(a1.g, a2.g)
    assert not np.allclose(_wind(a1)[1:], _wind(c)[1:])


def test_calm_and_constant_wind_write_nothing_per_step(tmp_path):
    for env, on in (("", False), ("environment: {wind_ned: [0, 5, 0]}\n", False),
                    ("environment: {wind_ned: [0, 5, 0], shear: power}\n", True), (TURB[len(THREE):], True)):
        scn = load_scenario(write(tmp_path, THREE + env)).with_duration(0.1)
        b = JSBSimBackend()
        b.start(scn, initial_configurations(scn))
        assert b.atm_on is on, env
        b.close()
    rec = sim.simulate(load_scenario(write(tmp_path, THREE)).with_duration(0.2), JSBSimBackend())
    assert np.max(np.abs(_wind(rec))) < 1e-9  # calm: JSBSim's total wind is zero


def _csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_cli_run_with_turbulence_end_to_end(capsys, tmp_path):
    text = THREE.replace("duration: 20.0", "duration: 2.0") + (
        "environment: {turbulence: moderate, wind_ned: [0, 3, 0], shear: {model: log, z0_m: 0.05}}\n")
    out = tmp_path / "out"
    code, stdout, err = run_cli(capsys, "run", write(tmp_path, text), "--backend", "jsbsim", "--out", out)
    assert code == 0, err
    rows = _csv(out / "jsbsim.csv")
    we = np.array([float(r["wind_e"]) for r in rows if r["agent"] == "F1"][1:])
    h = -np.array([float(r["z"]) for r in rows if r["agent"] == "F1"][1:])
    mean_e = 3.0 * np.log(h / 0.05) / np.log(6.096 / 0.05)  # the log law from the wind at 20 ft
    sigma = field_parameters(load_scenario(write(tmp_path, text))).sigma_h_mps  # about 2.1 m/s at 120 m
    # a 2 s record's mean gust is one draw of the large eddies (its spread: about sigma)
    assert abs(np.mean(we - mean_e)) < 3 * sigma and np.std(we - mean_e) > 0.1
    assert (out / "wind.png").stat().st_size > 10_000
    import json

    summary = json.loads((out / "summary.json").read_text())
    assert "wind.png" in summary["plots"] and summary["backends"]["jsbsim"]["status"] == "ok"


@pytest.mark.parametrize("env, path", [
    ("{turbulence_field: fog}", "environment.turbulence_field"),
    ("{spectrum: dryden}", "environment.spectrum"),
    ("{turbulence: light, turbulence_field: jsbsim, sigma_mps: 1}", "environment.sigma_mps"),
    ("{turbulence: light, scale_length_m: -3}", "environment.scale_length_m"),
    ("{shear: {model: log, z0_m: 10}}", "environment.shear.z0_m"),
    ("{shear: cubic}", "environment.shear"),
    ("{shear: {model: power, z0_m: 1}}", "environment.shear.z0_m"),
    ("{wind_gradient_per_s: [1, 2]}", "environment.wind_gradient_per_s"),
    ("{wind_gradient_per_s: [[0, 0], [0, 5]]}", "environment.wind_gradient_per_s[1][1]"),
    ("{gusts: 3}", "environment.gusts"),
])
def test_bad_environment_exits_2_with_the_key_path(capsys, tmp_path, env, path):
    code, _, err = run_cli(capsys, "check", write(tmp_path, THREE + f"environment: {env}\n"))
    assert code == 2 and f": {path}: " in err and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1


def test_sweep_varies_the_keys_and_the_seed_draws_a_new_field(capsys, tmp_path):
    from fwformation.analysis.sweep import make_plan

    p = write(tmp_path, TURB.replace("duration: 20.0", "duration: 1.0"))
    plan = make_plan(p, ["environment.turbulence=light,severe", "environment.turbulence_field=coherent,jsbsim"], [0, 1],
                     backend="jsbsim")
    envs = {(r.params["environment.turbulence"], r.params["environment.turbulence_field"]) for r in plan.runs}
    assert envs == {("light", "coherent"), ("light", "jsbsim"), ("severe", "coherent"), ("severe", "jsbsim")}
    code, out, err = run_cli(capsys, "sweep", p, "--set", "environment.turbulence=light,moderate", "--seeds", "2",
                             "--backend", "jsbsim", "--dry-run", "--out", tmp_path / "sw")
    assert code == 0, err
    scn = load_scenario(p).with_duration(1.0)
    f0, f1 = build_atmosphere(scn.with_seed(0)).field, build_atmosphere(scn.with_seed(1)).field
    assert not np.allclose(f0.hi, f1.hi) and not np.allclose(f0.lo, f1.lo)


def test_vehicle_flies_the_scenario_atmosphere(tmp_path):
    """fwformation vehicle: trimmed in the mean wind (its ground speed along the heading is the slot
    speed) and, every FDM step, JSBSim's total wind is the atmosphere's wind at its position."""
    from fwformation.cli.vehicle import MavlinkVehicle

    scn = load_scenario(write(tmp_path, WINDY))
    atm = build_atmosphere(scn)
    g0 = initial_configurations(scn)
    pos, heading = g0[1, :3, 3], math.pi / 2 + 0.1
    veh = MavlinkVehicle(None, 2, find_airframe("aerosonde"), pos, heading, 24.0, (47.397742, 8.545594, 0.0),
                         100.0, atm)
    v = veh.v_ned()
    assert np.allclose(v[:2], 24.0 * np.array([math.cos(heading), math.sin(heading)]), atol=0.3)
    for _ in range(30):
        p, t = veh.position(), veh.t
        veh.step()
        got = np.array([veh.fdm[f"atmosphere/total-wind-{c}-fps"] for c in ("north", "east", "down")]) * FT
        assert np.allclose(got, atm.wind(p[None], t)[0], atol=1e-9)


def test_gust_statistics_of_a_coherent_run(tmp_path):
    scn = load_scenario(write(tmp_path, HIGH)).with_duration(3.0)
    st = gust_statistics(scn, sim.simulate(scn, JSBSimBackend()))
    assert set(st) == {"L", "F1", "F2"} and st["L"]["corr_with_root"] == pytest.approx([1, 1, 1])
    assert 20 < st["F1"]["separation_m"] < 40 and min(st["F1"]["corr_with_root"][:2]) > 0.5


def test_aircraft_start_trimmed_in_the_gust_around_them(tmp_path):
    """At t = 0 each aircraft is trimmed in the wind where it is, gust included: severe turbulence at
    600 m (sigma about 5 m/s) does not hit them as a step at the first FDM step (it stalled two of
    three seeds' followers at t = 0.01 s when they were trimmed in the mean wind)."""
    text = HIGH.replace("{turbulence: moderate}", "{turbulence: severe}")
    for seed in range(3):
        scn = load_scenario(write(tmp_path, text)).with_duration(0.3).with_seed(seed)
        rec = sim.simulate(scn, JSBSimBackend())
        assert rec.status == "ok", (seed, rec.message)
        alpha = rec.extras["alpha_rad"]
        # the first row (two FDM steps) changes alpha only as the gust along the first 0.5 m does (the
        # field's gradient: up to 0.5 deg here), not by the gust itself (atan(|w| / V): 10-20 deg)
        assert np.max(np.abs(alpha[1] - alpha[0])) < math.radians(1.5), (seed, np.degrees(alpha[:3]))
        atm = build_atmosphere(scn)
        g0 = initial_configurations(scn)
        want = np.array([atm.start_wind(g0[i, :3, 3]) for i in range(3)])
        assert np.allclose(_wind(rec)[0], want, atol=1e-6)  # trimmed in it: JSBSim's wind at t = 0 is the gust
