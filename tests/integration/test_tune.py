"""`fwformation tune`: the identified model predicts JSBSim's responses; the tuned file flies; clear errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from fwformation.backends.jsbsim import identify
from fwformation.backends.jsbsim.airframe import bare_stock_airframe, find_airframe
from fwformation.config.scenario import bundled_dir

from helpers import run_cli

pytestmark = pytest.mark.jsbsim

CUB = find_airframe("J3Cub")


def _response(af, v, prop, amount, out_prop, seconds, frozen=False):
    fdm, tp = identify._trimmed(af, v)
    if frozen:
        identify._frozen(fdm)
        for _ in range(100):
            fdm.run()
    x0 = fdm[out_prop]
    fdm[prop] = fdm[prop] + amount
    n = int(round(seconds / identify.DT_S))
    t = (np.arange(n) + 1) * identify.DT_S
    y = np.empty(n)
    for i in range(n):
        fdm.run()
        y[i] = fdm[out_prop]
    return t, y - x0


def test_identified_roll_mode_predicts_another_aileron_step():
    rm = identify.roll_mode(CUB, 28.0)  # from a 0.1 step
    t, p = _response(CUB, 28.0, "fcs/aileron-cmd-norm", 0.04, "velocities/p-rad_sec", 0.6)
    pred = rm["p_per_aileron"] * 0.04 * (1.0 - np.exp(-t / rm["tau_s"]))
    assert 0.03 < rm["tau_s"] < 0.5
    assert np.sqrt(np.mean((p - pred) ** 2)) < 0.15 * abs(p).max()


def test_identified_short_period_predicts_another_elevator_step():
    sp = identify.short_period(CUB, 28.0)  # from a -0.05 step
    t, a = _response(CUB, 28.0, "fcs/elevator-cmd-norm", -0.03, "aero/alpha-rad", 1.5)
    k = a[-1]  # the fitted gain scales with the step; the shape is the identified one
    wn, z = sp["omega_n_radps"], sp["zeta"]
    pred = identify._second_order_step(t, k, wn, min(z, 0.99))
    assert sp["fit_residual"] < 0.05
    assert np.sqrt(np.mean((a - pred) ** 2)) < 0.1 * abs(a).max()


def test_identified_engine_lag_predicts_a_throttle_cut():
    eng = identify.thrust_response(CUB, 28.0)  # from a +0.1 step
    t, thrust = _response(CUB, 28.0, "fcs/throttle-cmd-norm", -0.1, "propulsion/engine/thrust-lbs", 4.0, frozen=True)
    thrust = thrust * identify.LBF
    # the same lag both ways; the thrust per throttle to 30 % (a piston engine and propeller are not linear
    # in the throttle: the cut gives some 20 % less per unit than the step up it was identified on)
    assert thrust[-1] == pytest.approx(-0.1 * eng["thrust_per_throttle_N"], rel=0.3)
    t63 = t[np.argmax(thrust / thrust[-1] >= 1 - math.exp(-1))]
    assert t63 == pytest.approx(eng["t63_s"], rel=0.25)


def test_identified_slip_drag_is_the_models_drag_due_to_sideslip():
    """JSBSim's J3Cub.xml gives the drag due to sideslip as ``qbar S CD_beta(beta)``, its table linear from 0 to
    0.05 at |beta| = 0.26 rad: the identified drag over ``qbar S`` follows it (alpha moves a little in the slip)."""
    sl = identify.slip_drag(CUB, 28.0, rudders=(0.1, 0.2))
    fdm, _tp = identify._trimmed(CUB, 28.0)
    qs = fdm["aero/qbar-psf"] * fdm["metrics/Sw-sqft"] * identify.LBF  # N per unit coefficient
    for b, d in zip(sl["beta_rad"], sl["drag_N"]):
        assert 0.03 < b < 0.2
        assert d / qs == pytest.approx(0.05 * b / 0.26, rel=0.1)


@pytest.mark.parametrize("betas, drags, want", [
    # drag linear in sideslip (2000 N/rad): the cap of 0.25 rad binds, its drag 500 N over 1000 N per throttle
    ([0.05, 0.1, 0.15, 0.3], [100.0, 200.0, 300.0, 600.0], (0.25, 0.5)),
    # a stiff rudder: half of it holds 0.12 rad (the last step), 240 N
    ([0.025, 0.05, 0.075, 0.12], [50.0, 100.0, 150.0, 240.0], (0.12, 0.24)),
    # no drag due to sideslip (the Beard & McLain Aerosonde): no slip
    ([0.05, 0.1, 0.15, 0.3], [0.0, 0.5, 1.0, 2.0], (0.0, 0.0)),
])
def test_slip_design_from_the_identified_steps(betas, drags, want):
    from fwformation.backends.jsbsim.tune import slip_design

    ident = {"slip": {"rudder": [0.1, 0.2, 0.3, 0.5], "beta_rad": betas, "drag_N": drags},
             "design_speed_mps": 30.0, "mass_kg": 400.0, "engine": {"thrust_per_throttle_N": 1000.0}}
    got = slip_design(ident)
    assert got == pytest.approx(want, abs=1e-12)
    if want[0] > 0:  # worth it: more than 0.3 m/s of descent at the design speed
        assert want[1] * 1000.0 * 30.0 / (400.0 * 9.80665) > 0.3


def test_tune_writes_a_file_that_flies(capsys, tmp_path):
    out = tmp_path / "c172r.yaml"
    code, stdout, err = run_cli(capsys, "tune", "c172r", "--out", out, "--no-check")
    assert code == 0, err
    assert f"wrote {out}" in stdout
    af = find_airframe(str(out))
    lim = af.limits
    assert lim["min_airspeed_mps"] < lim["airspeed_envelope_mps"][0] < lim["airspeed_envelope_mps"][1]
    assert af.data["energy"]["te_ff"] > 0 and af.data["autopilot"]["p_kp"] > 0
    assert 0.0 < af.data["energy"]["slip_max"] <= 0.25 and af.data["energy"]["slip_span"] > 0.0  # it has drag due to sideslip
    from fwformation.backends.jsbsim.tune import verify

    res = verify(af.data, duration=8.0, bound_m=3.0)  # a short check flight with the written file
    assert res["worst_rms_2nd_half_m"] < 3.0


@pytest.mark.slow
def test_the_shipped_stock_files_are_the_tuners_output(tmp_path):
    """aircraft/stock/c172p.yaml and J3Cub.yaml were regenerated by `fwformation tune`: doing it again gives them."""
    from fwformation.backends.jsbsim.tune import design, identify_model

    for name in ("c172p", "J3Cub"):
        shipped = yaml.safe_load((bundled_dir("aircraft") / "stock" / f"{name}.yaml").read_text())
        again = design(identify_model(bare_stock_airframe(name)))
        from fwformation.backends.jsbsim.tune import _plain

        assert _plain(again) == shipped, name


def test_models_it_cannot_tune_exit_2_and_say_why(capsys, tmp_path):
    code, _, err = run_cli(capsys, "tune", "SGS", "--out", tmp_path / "s.yaml")
    assert code == 2 and "no engine" in err
    code, _, err = run_cli(capsys, "tune", "nosuch", "--out", tmp_path / "n.yaml")
    assert code == 2 and "no JSBSim model 'nosuch'" in err
    code, _, err = run_cli(capsys, "tune", "c310", "--out", tmp_path / "c.yaml")
    assert code == 2 and "2 engines" in err
    (tmp_path / "x.yaml").write_text("x: 1\n")
    code, _, err = run_cli(capsys, "tune", "c172r", "--out", tmp_path / "x.yaml")
    assert code == 2 and "exists (--force overwrites it)" in err
    assert not (tmp_path / "s.yaml").exists() and not (tmp_path / "n.yaml").exists()


def test_a_loop_that_cannot_fly_the_check_is_a_fault_exit_3(capsys, tmp_path, monkeypatch):
    from fwformation.backends.jsbsim import tune as tune_mod
    from fwformation.errors import SimulationFault

    data = yaml.safe_load((bundled_dir("aircraft") / "stock" / "J3Cub.yaml").read_text())
    with pytest.raises(SimulationFault, match="does not hold the check formation"):
        tune_mod.verify(data, duration=4.0, bound_m=1e-4)
    broken = dict(data, energy=dict(data["energy"], te_ff=-5.0, te_kp=-5.0))  # throttle the wrong way
    with pytest.raises(SimulationFault):
        tune_mod.verify(broken, duration=20.0, bound_m=1.0)

    def failing(model, check=True):
        raise SimulationFault(f"{model}: the tuned inner loop cannot fly the check formation: stalled")

    monkeypatch.setattr(tune_mod, "tune", failing)
    code, _, err = run_cli(capsys, "tune", "J3Cub", "--out", tmp_path / "j.yaml")
    assert code == 3 and "cannot fly the check formation" in err and not (tmp_path / "j.yaml").exists()
