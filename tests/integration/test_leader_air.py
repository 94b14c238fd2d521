"""The leader's reference riding the air's vertical motion (``backend.leader_air``) in the JSBSim co-simulation."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

import jsbsim  # noqa: F401  - a required dependency

from fwformation.backends.jsbsim.backend import JSBSimBackend
from fwformation.config.scenario import load_scenario
from fwformation.sim import loop as sim

from helpers import THREE, run_cli, write

pytestmark = pytest.mark.jsbsim

ROUGH = THREE.replace("duration: 20.0", "duration: 12.0") + (
    "environment: {turbulence: moderate, sigma_mps: 2.5}\n")


def _with(text, backend_keys):
    return text.replace("inner_loop: path}", f"inner_loop: energy, {backend_keys}}}")


def _offsets_from_the_recorded_wind(rec, scn):
    """The offset at every step, recomputed from the root's recorded vertical wind and throttle
    (docs/flight_control.md's recurrence; with ``spare_power`` the recovery pauses at the throttle stop it would
    push against: up at full, down at idle, the saturation low-passed over 1 s; with ``formation_power`` the stop
    is any aircraft's: full if one is at full, else idle if one is at idle)."""
    spec, dt = scn.backend, scn.dt_s
    w = rec.extras["wind_d"][:, scn.dag.root] - scn.environment.wind_ned_mps[2]
    thr = rec.extras["cmd_throttle"][:, scn.dag.root]
    if spec.leader_air_recovery == "formation_power":
        every = rec.extras["cmd_throttle"]
        thr = np.where(every.max(axis=1) >= 0.98, 1.0, np.where(every.min(axis=1) <= 0.02, 0.0, 0.5))
    a = dt / (spec.leader_air_filter_s + dt)
    a_s = dt / (1.0 + dt)
    inv_t = 0.0 if spec.leader_air_recovery_s is None else 1.0 / spec.leader_air_recovery_s
    d, lp, sat, out = 0.0, w[0], 0.0, [0.0]
    for k in range(rec.n_rows - 1):  # the last row's step is not flown
        lp += a * (w[k] - lp)
        r = inv_t * d
        if spec.leader_air_recovery in ("spare_power", "formation_power"):
            sat += a_s * ((1.0 if thr[k] >= 0.98 else -1.0 if thr[k] <= 0.02 else 0.0) - sat)
            r *= 1.0 - max(sat if r > 0 else -sat, 0.0)
        d += dt * (lp - r)
        out.append(d)
    return np.array(out)


@pytest.mark.parametrize("seed", [3, 6])
@pytest.mark.parametrize("keys", ["leader_air: auto", "leader_air: vertical, leader_air_recovery_s: null, "
                                  "leader_air_filter_s: 0",
                                  "leader_air: vertical, leader_air_recovery_s: 8, leader_air_recovery: always",
                                  "leader_air: vertical, leader_air_recovery_s: 8, leader_air_recovery: formation_power"],
                         ids=["default", "no-filter-no-recovery", "always-recovering", "formation-power"])
def test_the_reference_rides_the_root_s_vertical_wind_and_the_root_follows_it(tmp_path, keys, seed):
    text = ROUGH.replace("dt: 0.02", f"dt: 0.02\nseed: {seed}")
    scn = load_scenario(write(tmp_path, _with(text, keys)))
    rec = sim.simulate(scn, JSBSimBackend())
    held = sim.simulate(load_scenario(write(tmp_path, _with(text, "leader_air: none"), "n.yaml")), JSBSimBackend())
    assert rec.status == "ok" and held.status == "ok", rec.message
    assert "leader_air" not in held.info
    d = _offsets_from_the_recorded_wind(rec, scn)
    info = rec.info["leader_air"]
    assert info["offset_d_m"] == pytest.approx(d[-1], abs=2e-3)
    assert info["max_abs_offset_m"] == pytest.approx(np.max(np.abs(d)), abs=2e-3)
    assert np.max(np.abs(d)) > 5.0  # these seeds' gusts move it by metres: the comparison below can tell
    if scn.backend.leader_air_recovery == "spare_power" and scn.backend.leader_air_recovery_s is not None:
        # the root's throttle met its stops in these gusts: the recurrence without the pause is another offset
        always = dataclasses.replace(scn, backend=dataclasses.replace(scn.backend, leader_air_recovery="always"))
        assert np.max(np.abs(_offsets_from_the_recorded_wind(rec, always) - d)) > 0.05
    if scn.backend.leader_air_recovery == "formation_power":
        # the followers met their stops apart from the root's: the root's own pause is another offset
        own = dataclasses.replace(scn, backend=dataclasses.replace(scn.backend, leader_air_recovery="spare_power"))
        assert np.max(np.abs(_offsets_from_the_recorded_wind(rec, own) - d)) > 0.05
    # the root flies the moved reference: its height against the same run without it follows the offset, with the
    # lag of its formation law (ka 0.3 turns a velocity demand into a path angle at about 0.3 1/s)
    moved = rec.g[:, scn.dag.root, 2, 3] - held.g[:, scn.dag.root, 2, 3]
    assert np.corrcoef(d, moved)[0, 1] > 0.9
    assert 0.3 < np.polyfit(d, moved, 1)[0] < 1.2


def test_calm_air_has_nothing_to_ride(tmp_path):
    """The default in calm air and in a steady wind changes nothing: the same flight bit for bit as ``none``."""
    for env in ("", "environment: {wind_ned: [0, 3, 0.5]}\n"):
        text = THREE.replace("duration: 20.0", "duration: 2.0") + env
        a = sim.simulate(load_scenario(write(tmp_path, _with(text, "leader_air: none"), "a.yaml")), JSBSimBackend())
        b = sim.simulate(load_scenario(write(tmp_path, _with(text, "leader_air: vertical"), "b.yaml")), JSBSimBackend())
        assert "leader_air" not in b.info
        assert np.array_equal(a.g, b.g) and np.array_equal(a.cmd, b.cmd)


def test_cli_reports_the_offset_in_the_summary(capsys, tmp_path):
    text = _with(ROUGH.replace("duration: 12.0", "duration: 3.0"), "leader_air: vertical")
    out = tmp_path / "out"
    code, stdout, err = run_cli(capsys, "run", write(tmp_path, text), "--backend", "jsbsim", "--out", out)
    assert code == 0, err
    entry = json.loads((out / "summary.json").read_text())["backends"]["jsbsim"]
    assert entry["leader_air"]["mode"] == "vertical"
    assert entry["leader_air"]["max_abs_offset_m"] >= abs(entry["leader_air"]["offset_d_m"]) > 0.0
    said = next(ln for ln in stdout.splitlines() if "the leader's reference rode the air" in ln)
    assert f"{-entry['leader_air']['offset_d_m']:+.2f} m in height" in said


@pytest.mark.parametrize("keys, path", [
    ("leader: virtual, leader_air: vertical", "backend.leader_air"),
    ("leader_air: sideways", "backend.leader_air"),
    ("leader_air_recovery_s: -4", "backend.leader_air_recovery_s"),
    ("leader_air_filter_s: fast", "backend.leader_air_filter_s"),
    ("leader_air_tilt: 1", "backend.leader_air_tilt"),
    ("leader_air_recovery: sometimes", "backend.leader_air_recovery"),
])
def test_bad_leader_air_exits_2_with_the_key_path(capsys, tmp_path, keys, path):
    code, _, err = run_cli(capsys, "check", write(tmp_path, _with(THREE, keys)))
    assert code == 2 and f": {path}: " in err and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1


def test_a_virtual_leader_leaves_the_default_off(tmp_path):
    scn = load_scenario(write(tmp_path, _with(ROUGH.replace("duration: 12.0", "duration: 1.0"), "leader: virtual")))
    rec = sim.simulate(scn, JSBSimBackend())
    assert rec.status == "ok" and "leader_air" not in rec.info


@pytest.mark.parametrize("env, keys, on", [
    ("{turbulence: moderate}", "", True),
    ("{turbulence: light}", "", True),
    ("{turbulence: severe}", "", False),  # auto: the ride's swing stalls the slow-edge slots (docs)
    ("{turbulence: moderate, turbulence_field: jsbsim}", "", False),  # the followers' gusts are their own
    ("{turbulence: moderate, turbulence_field: jsbsim}", "leader_air: vertical", True),
    ("{turbulence: severe}", "leader_air: vertical", True),
    ("{turbulence: moderate}", "leader_air: none", False),
    ("{wind_ned: [0, 0, -2]}", "leader_air: vertical", False),  # a steady updraft is the scenario's reference
])
def test_when_the_reference_rides(tmp_path, env, keys, on):
    from fwformation.sim.airmass import LeaderAir

    text = THREE + f"environment: {env}\n"
    scn = load_scenario(write(tmp_path, _with(text, keys) if keys else text))
    assert LeaderAir(scn, ("body_roll", "wind_d"), False).on is on
    assert LeaderAir(scn, ("body_roll",), False).on is False  # a backend that reports no wind
    assert LeaderAir(scn, ("wind_d",), True).on is False  # a virtual root


@pytest.mark.parametrize("keys", ["leader_air: vertical", "leader_air: vertical, leader_air_tilt: true"])
def test_lane_and_generic_loop_ride_the_same_air_bit_for_bit(tmp_path, keys):
    scn = load_scenario(write(tmp_path, _with(ROUGH.replace("duration: 12.0", "duration: 2.0"), keys)))
    generic = sim.simulate(scn, JSBSimBackend(), lane=False)
    backend = JSBSimBackend()
    laned = sim.simulate(scn, backend)
    assert getattr(backend, "lane_times", None), "the lane was not taken"
    assert generic.status == laned.status == "ok"
    assert generic.info["leader_air"] == laned.info["leader_air"] and laned.info["leader_air"]["max_abs_offset_m"] > 0
    for name in ("g", "cmd", "pos_err_m", "att_err_rad"):
        assert np.array_equal(getattr(generic, name), getattr(laned, name)), name
