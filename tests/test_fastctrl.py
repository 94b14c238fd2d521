"""The compiled controller step agrees with the numpy reference implementation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("numba")

from fwformation.backends import get_backend
from fwformation.fastctrl import FastFormationController, integrate
from fwformation.formation import initial_configurations
from fwformation.lie import se3_exp
from fwformation.scenario import bundled_dir, load_scenario
from fwformation.sim import FormationController, SimulationFault, simulate

VARIANTS = [
    {},
    {"virtual_parent_twist": "linear"},
    {"prti_feedforward": "none"},
    {"attitude_form": "paper"},
]


@pytest.mark.parametrize("name", ["paper_5_helix", "paper_10_table1", "paper_5_line"])
@pytest.mark.parametrize("variant", VARIANTS, ids=lambda v: ",".join(f"{k}={x}" for k, x in v.items()) or "default")
def test_step_matches_numpy_on_random_states(name, variant):
    scn = load_scenario(bundled_dir("scenarios") / f"{name}.yaml")
    scn = dataclasses.replace(scn, controller=dataclasses.replace(scn.controller, **variant))
    rng = np.random.default_rng(11)
    slow, fast = FormationController(scn), FastFormationController(scn)
    g0 = initial_configurations(scn)
    for trial in range(4):
        g = g0 @ se3_exp(rng.normal(scale=[0.1, 0.1, 0.1, 3, 3, 3], size=(scn.dag.n, 6)))
        g_ref = scn.reference.g0 @ se3_exp(rng.normal(scale=0.05, size=6))
        xi_ref = scn.reference.twist(trial * 7.0)
        meas = None if trial % 2 == 0 else rng.normal(scale=[0.05] * 3 + [20, 0.5, 0.5], size=(scn.dag.n, 6))
        a, b = slow.step(g_ref, xi_ref, g, meas), fast.step(g_ref, xi_ref, g, meas)
        assert b.cmd == pytest.approx(a.cmd, abs=1e-10)
        assert b.raw == pytest.approx(a.raw, abs=1e-10)
        assert np.array_equal(a.active, b.active)
        assert b.pos_err_m == pytest.approx(a.pos_err_m, abs=1e-10)
        assert b.att_err_rad == pytest.approx(a.att_err_rad, abs=1e-10)
        assert b.R_bar == pytest.approx(a.R_bar, abs=1e-12)


def test_whole_run_matches_numpy():
    scn = load_scenario(bundled_dir("scenarios") / "paper_10_table1.yaml").with_duration(3.0)
    a = simulate(scn, get_backend("kinematic"), engine="numpy")
    b = simulate(scn, get_backend("kinematic"), engine="numba")
    assert b.g == pytest.approx(a.g, abs=1e-8)
    assert b.pos_err_m == pytest.approx(a.pos_err_m, abs=1e-8)


def test_integrate_is_the_exponential():
    rng = np.random.default_rng(2)
    g = se3_exp(rng.normal(size=(7, 6)))
    xi = rng.normal(size=(7, 6))
    assert integrate(g, xi, 0.3) == pytest.approx(g @ se3_exp(0.3 * xi), abs=1e-13)


def test_fault_when_the_slot_cannot_move(tmp_path):
    """omega x p_bar + v = 0 (a slot on the turn centre) is a fault naming the agent, in both engines."""
    from helpers import write

    text = """\
name: centre
duration: 1.0
dt: 0.1
reference: {v: 20.0, omega: [0, 0, 0.2], initial: {position: [0, 0, -100]}}
agents:
  - {id: L, parents: []}
  - {id: C, parents: [L], offset: [0, 100, 0]}
"""
    scn = load_scenario(write(tmp_path, text))
    for engine in ("numpy", "numba"):
        rec = simulate(scn, get_backend("kinematic"), engine=engine)
        assert rec.status == "fault" and rec.fault_agent == "C" and rec.n_rows == 0, engine
        assert "does not move" in rec.message
    with pytest.raises(SimulationFault):
        FastFormationController(scn).step(scn.reference.g0, scn.reference.twist(0.0), initial_configurations(scn))
